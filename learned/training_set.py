"""The encoder's training set: the same motion windows on many characters, cached with a manifest.

Each clip is resampled to ``fps`` and retargeted whole onto every character
by each initialisation (``copy``, ``ik``), through the same pipeline as
``refm retarget``; the source on its own skeleton is one more view. The
body-joint positions (``learned.features``) are cut into non-overlapping
windows of ``window_frames``; a motion identity is (clip, window). The
heading needs no canonicalisation here: the features are heading-free.

Splits are by clip (``split="clip"``: the windows of a held-out clip never
meet training), or by window for tiny sets (``split="window"``). One
``.npz`` per clip is written atomically under ``cache/clips`` (by ``workers``
processes, one clip each at a time; the files do not depend on how many); the manifest
(``cache/manifest.json``) holds the hash of the inputs (clip bytes,
character rest skeletons, this configuration, the ``refm_opt`` sources that
retarget, ``RETARGET_SOURCES``), so an unchanged set is loaded, not rebuilt, and an interrupted
build resumes clip by clip.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from refm_opt.digests import file_digest
from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_text
from refm_opt.io.loaders import LoadedTarget, load_clip
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.processes import worker_context

from learned.features import body_positions, rest_body_positions

log = logging.getLogger(__name__)
FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class TrainingSetConfig:
    """How the set is cut and split."""

    window_frames: int = 60
    fps: float = 60.0
    inits: tuple[str, ...] = ("copy", "ik")
    split: str = "clip"  # "clip" or "window"
    val_fraction: float = 0.1
    test_fraction: float = 0.1
    seed: int = 0


@dataclass(frozen=True)
class TrainingSet:
    """N windows (views) of body positions with their labels.

    Attributes
    ----------
    positions : (N, T, 22, 3) float32, metres
    rest : (N, 22, 3) float32, metres, rest positions of the view's rig
    identity : (N,) int, motion identity (clip, window) index into ``identities``
    character : (N,) int, index into ``characters`` (the source skeleton is ``source:<clip folder>``)
    init : (N,) int, index into ``inits`` (``source`` for the source view)
    split : (number of identities,) int, index into ``SPLITS``
    """

    positions: np.ndarray
    rest: np.ndarray
    identity: np.ndarray
    character: np.ndarray
    init: np.ndarray
    split: np.ndarray
    identities: tuple[str, ...]
    characters: tuple[str, ...]
    inits: tuple[str, ...]
    manifest_hash: str

    def views(self, split: str) -> np.ndarray:
        """Indices (n,) of the views whose identity is in ``split``."""
        return np.flatnonzero(self.split[self.identity] == SPLITS.index(split))


def _character_digest(target: LoadedTarget) -> str:
    sk = target.skeleton
    h = hashlib.sha256("|".join(sk.names).encode())
    h.update(np.ascontiguousarray(sk.offsets, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(sk.rest_rotations, dtype=np.float64).tobytes())
    return h.hexdigest()


RETARGET_SOURCES = ("retarget", "mapping", "io", "kinematics.py", "quaternion.py", "skeleton.py", "resample.py",
                    "canonical.py", "facing.py", "pipeline.py", "data/mixamo65.tsv")


def code_digest() -> str:
    """Digest of the ``refm_opt`` sources that make the views (``RETARGET_SOURCES``): a change rebuilds the set."""
    import refm_opt

    root = Path(refm_opt.__file__).parent
    h = hashlib.sha256()
    for name in RETARGET_SOURCES:
        for path in sorted((root / name).rglob("*.py")) if (root / name).is_dir() else [root / name]:
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def manifest_of(clips: list[Path], characters: dict[str, LoadedTarget], config: TrainingSetConfig) -> dict:
    """The inputs of a set: clip digests, character digests, the configuration, the retargeting code, the format."""
    return {
        "format": FORMAT_VERSION,
        "code": code_digest(),
        "config": asdict(config),
        "clips": {f"{p.parent.name}/{p.name}": file_digest(p) for p in clips},
        "characters": {name: _character_digest(t) for name, t in sorted(characters.items())},
    }


def _digest(obj: dict) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def clip_views(clip_path: Path, characters: dict[str, LoadedTarget], config: TrainingSetConfig) -> dict:
    """Windows of one clip on every character and init: arrays for ``np.savez`` (see ``TrainingSet``)."""
    clip = load_clip(clip_path)
    views, rests, names, inits = [], [], [], []
    source_added = False
    for name, target in characters.items():
        for init in config.inits:
            result = retarget(clip, target, RetargetOptions(init=init, fps=config.fps))
            if not source_added:
                src = result.pair.source
                views.append(body_positions(src.skeleton, src.mapping, src.motion))
                rests.append(rest_body_positions(src.skeleton, src.mapping))
                names.append(f"source:{clip_path.parent.name}")
                inits.append("source")
                source_added = True
            tgt = result.pair.target
            views.append(body_positions(tgt.skeleton, tgt.mapping, result.motion))
            rests.append(rest_body_positions(tgt.skeleton, tgt.mapping))
            names.append(name)
            inits.append(init)
    T = views[0].shape[0]
    W = config.window_frames
    n = T // W
    pos = np.stack(views)[:, :n * W].reshape(len(views), n, W, *views[0].shape[1:])
    return {"positions": pos.astype(np.float32), "rest": np.stack(rests).astype(np.float32),
            "characters": np.array(names), "inits": np.array(inits)}


def clip_key(path: Path) -> str:
    """A clip's name in the training set: ``<folder>/<file>``."""
    return f"{path.parent.name}/{path.name}"


def clip_splits(clips: list[Path], config: TrainingSetConfig = TrainingSetConfig()) -> dict[Path, str]:
    """Each clip's split (``SPLITS``) under a by-clip split of ``config``: the encoder's split of the same clips
    (when every clip gives it a window), so its held-out clips stay held out for what is trained on it."""
    keys = [(clip_key(p), 0) for p in clips]
    return {p: SPLITS[s] for p, s in zip(clips, _split_identities(keys, replace(config, split="clip")))}


def _split_identities(keys: list[tuple[str, int]], config: TrainingSetConfig) -> np.ndarray:
    """Split index (n,) per identity (clip, window): by clip or by window, seeded."""
    rng = np.random.default_rng(config.seed)
    units = sorted({k[0] for k in keys}) if config.split == "clip" else sorted(set(keys))
    order = rng.permutation(len(units))
    n_test = max(1, int(round(config.test_fraction * len(units))))
    n_val = max(1, int(round(config.val_fraction * len(units))))
    if len(units) < n_test + n_val + 1:
        raise InputError(f"{len(units)} {config.split}s cannot be split into train, validation and test")
    split_of = {}
    for rank, i in enumerate(order):
        split_of[units[i]] = 2 if rank < n_test else (1 if rank < n_test + n_val else 0)
    return np.array([split_of[k[0] if config.split == "clip" else k] for k in keys], dtype=np.int64)


_POOL_INPUTS: tuple | None = None


def _set_pool_inputs(characters: dict, config: TrainingSetConfig) -> None:
    """Worker initialiser: the characters and configuration every task of the pool uses (passed once)."""
    global _POOL_INPUTS
    _POOL_INPUTS = (characters, config)


def _write_clip_views(item: tuple[Path, Path], characters: dict | None = None,
                      config: TrainingSetConfig | None = None) -> None:
    """Write one clip's views to its cache file atomically (in a worker: the characters the parent set)."""
    if characters is None:
        characters, config = _POOL_INPUTS
    clip, file = item
    arrays = clip_views(clip, characters, config)
    tmp = file.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, file)


def build_training_set(clips: list[Path], characters: dict[str, LoadedTarget], cache: str | Path,
                       config: TrainingSetConfig = TrainingSetConfig(), progress: bool = True,
                       workers: int = 1) -> TrainingSet:
    """Build (or load, when the manifest matches) the training set of ``clips`` x ``characters``.

    Parameters
    ----------
    clips : source clip files (BVH, glTF).
    characters : name -> target (skeleton; mesh optional).
    cache : folder for the per-clip files and the manifest.
    workers : processes building clips at once (forked where available, else spawned).
    """
    if config.split not in ("clip", "window"):
        raise InputError(f"unknown split {config.split!r}; use 'clip' or 'window'")
    if not clips or not characters:
        raise InputError("the training set needs at least one clip and one character")
    cache = Path(cache)
    (cache / "clips").mkdir(parents=True, exist_ok=True)
    manifest = manifest_of(clips, characters, config)
    digest = _digest(manifest)
    per_clip, todo = {}, []
    for p in clips:
        key = clip_key(p)
        file = cache / "clips" / f"{p.parent.name}__{p.stem}_{_digest({**manifest, 'clips': manifest['clips'][key]})[:12]}.npz"
        per_clip[key] = file
        if not file.is_file():
            todo.append((p, file))
    bar = tqdm(total=len(clips), initial=len(clips) - len(todo), desc="training set", unit="clip", disable=not progress)
    if workers > 1 and len(todo) > 1:
        with worker_context().Pool(min(workers, len(todo)), initializer=_set_pool_inputs,
                                   initargs=(characters, config)) as pool:
            for _ in pool.imap_unordered(_write_clip_views, todo):
                bar.update()
    else:
        for item in todo:
            _write_clip_views(item, characters, config)
            bar.update()
    bar.close()
    atomic_write_text(cache / "manifest.json", json.dumps({**manifest, "hash": digest}, indent=1))
    return _assemble(per_clip, config, digest)


def _assemble(per_clip: dict[str, Path], config: TrainingSetConfig, digest: str) -> TrainingSet:
    pos, rest, ident, char, init, keys = [], [], [], [], [], []
    char_names: dict[str, int] = {}
    init_names: dict[str, int] = {}
    for key, file in per_clip.items():
        with np.load(file) as z:
            P, R = z["positions"], z["rest"]
            cs = [char_names.setdefault(str(c), len(char_names)) for c in z["characters"]]
            ins = [init_names.setdefault(str(i), len(init_names)) for i in z["inits"]]
        V, n = P.shape[:2]
        for w in range(n):
            ident.extend([len(keys)] * V)
            keys.append((key, w))
            pos.append(P[:, w])
            rest.append(R)
            char.extend(cs)
            init.extend(ins)
    if not keys:
        raise InputError(f"no clip is longer than one window ({config.window_frames} frames at {config.fps} fps)")
    return TrainingSet(
        positions=np.concatenate(pos), rest=np.concatenate(rest), identity=np.array(ident),
        character=np.array(char), init=np.array(init), split=_split_identities(keys, config),
        identities=tuple(f"{k}#{w}" for k, w in keys), characters=tuple(char_names), inits=tuple(init_names),
        manifest_hash=digest,
    )
