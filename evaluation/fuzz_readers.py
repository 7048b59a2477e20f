"""Seeded mutation fuzzing of the file readers: only ``InputError`` may escape, and it names the file and place.

Mutations (``mutate``): byte flips, line deletions, number substitutions
(0, -1, 1e308, nan, 3.5, huge integers) and, for glTF JSON, field changes
(a value replaced by a string, a negative or fractional index, null, a
list, or the key deleted). Each mutant is written to a file and read; the
outcome is ``read`` (accepted), ``refused`` (``InputError`` naming the file
and a place) or a defect (any other exception, or a message without the
file or place), which the run collects.

    python -m evaluation.fuzz_readers [--mutants 20000] [--seed 0] [--readers bvh,gltf,fbx] [--fbx-seed FILE]

prints a JSON line per reader (mutants, read, refused, defects, seconds)
and a table; the test suite runs 2,000 mutants per reader.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from refm_opt.errors import InputError
from evaluation.script import run_script

_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
_SUBSTITUTES = (b"0", b"-1", b"1e308", b"nan", b"3.5", b"99999999999", b"-0.0", b"x")
_PLACES = ("line", "field", "byte", "vertex", "joint", "frame", "accessor", "node", "buffer", "animation", "mesh",
           "skin", "channel", "record", "--")


def _json_field_change(data: bytes, rng: np.random.Generator) -> bytes:
    doc = json.loads(data)
    paths = []

    def walk(node, trail):
        if isinstance(node, dict):
            for k, v in node.items():
                paths.append(trail + [k])
                walk(v, trail + [k])
        elif isinstance(node, list):
            for i, v in enumerate(node):
                paths.append(trail + [i])
                walk(v, trail + [i])

    walk(doc, [])
    trail = paths[int(rng.integers(len(paths)))]
    holder = doc
    for key in trail[:-1]:
        holder = holder[key]
    choice = int(rng.integers(7))
    replacement = ("x", -1, 2.5, None, [1, 2], 10**9, True)[choice]
    if choice == 3 and isinstance(holder, dict):
        del holder[trail[-1]]
    else:
        holder[trail[-1]] = replacement
    return json.dumps(doc).encode()


def mutate(data: bytes, rng: np.random.Generator, json_fields: bool = False) -> bytes:
    """One random mutation of ``data`` (see the module notes)."""
    kinds = 4 if json_fields else 3
    kind = int(rng.integers(kinds))
    if kind == 0:  # byte flips
        out = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            out[int(rng.integers(len(out)))] ^= 1 << int(rng.integers(8))
        return bytes(out)
    if kind == 1:  # line deletions
        lines = data.split(b"\n")
        for _ in range(int(rng.integers(1, 3))):
            if len(lines) > 1:
                del lines[int(rng.integers(len(lines)))]
        return b"\n".join(lines)
    if kind == 2:  # number substitutions
        matches = list(_NUMBER.finditer(data))
        if not matches:
            return data
        m = matches[int(rng.integers(len(matches)))]
        sub = _SUBSTITUTES[int(rng.integers(len(_SUBSTITUTES)))]
        return data[: m.start()] + sub + data[m.end():]
    return _json_field_change(data, rng)


@dataclass
class FuzzResult:
    """Outcome counts of one reader's run and the defects found (mutant number, what escaped)."""

    reader: str
    mutants: int = 0
    read: int = 0
    refused: int = 0
    seconds: float = 0.0
    defects: list[tuple[int, str]] = field(default_factory=list)

    def row(self) -> dict:
        return {"reader": self.reader, "mutants": self.mutants, "read": self.read, "refused": self.refused,
                "defects": len(self.defects), "seconds": round(self.seconds, 3)}


def fuzz_reader(name: str, read: Callable[[Path], object], seed_file: Path, work: Path, mutants: int, seed: int = 0,
                json_fields: bool = False, progress: bool = False) -> FuzzResult:
    """Read ``mutants`` mutations of ``seed_file`` with ``read``; mutants are written under ``work``."""
    rng = np.random.default_rng(seed)
    data = seed_file.read_bytes()
    result = FuzzResult(name)
    target = work / f"mutant{seed_file.suffix}"
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=mutants, desc=name, unit="mutant")
    for k in range(mutants):
        target.write_bytes(mutate(data, rng, json_fields))
        result.mutants += 1
        try:
            read(target)
            result.read += 1
        except InputError as exc:
            text = str(exc)
            if str(target) not in text or not any(p in text for p in _PLACES):
                result.defects.append((k, f"message without file or place: {text}"))
            else:
                result.refused += 1
        except Exception as exc:  # a defect: the run records it rather than stopping
            result.defects.append((k, f"{type(exc).__name__}: {exc}"))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    result.seconds = time.perf_counter() - t0
    return result


def main(argv: list[str] | None = None) -> int:
    import tempfile

    from evaluation.fuzz_seeds import READERS, write_seed_files

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mutants", type=int, default=20000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--readers", default=",".join(READERS))
    p.add_argument("--fbx-seed", default="tests/data/blender/fbx/chain.fbx",
                   help="the FBX seed (default: the repository's Blender-written chain)")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        fbx_seed = Path(args.fbx_seed) if Path(args.fbx_seed).is_file() else None
        seeds = write_seed_files(Path(tmp), fbx_seed)
        for name in args.readers.split(","):
            if name not in seeds:
                print(f"{name}: no seed file (pass --fbx-seed FILE); skipped")
                continue
            read, json_fields = READERS[name]
            r = fuzz_reader(name, read, seeds[name], Path(tmp), args.mutants, args.seed, json_fields, progress=True)
            rows.append(r)
            print(json.dumps(r.row()))
            for k, what in r.defects[:5]:
                print(f"  defect at mutant {k}: {what}")
    print(f"{'reader':8s} {'mutants':>8s} {'read':>7s} {'refused':>8s} {'defects':>8s} {'seconds':>8s}")
    for r in rows:
        print(f"{r.reader:8s} {r.mutants:8d} {r.read:7d} {r.refused:8d} {len(r.defects):8d} {r.seconds:8.2f}")
    return 1 if any(r.defects for r in rows) else 0


if __name__ == "__main__":
    run_script(main)
