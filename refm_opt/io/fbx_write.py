"""FBX writing through Blender as a Python module (``bpy``), run in a subprocess with its own virtual environment.

Blender is GPL and large (about 1 GB installed) and pins ``numpy<2``, so it
stays out of the core's environment and process: ``refm setup-blender``
installs ``bpy==5.0.1`` (the last release for Python 3.11) into its own
venv, and ``fbx_bytes`` writes the character as GLB, has Blender's glTF
importer and FBX exporter turn it into FBX (``blender/glb_to_fbx.py``) and
returns the file's bytes. The venv is ``$REFM_BLENDER_VENV``, or
``$XDG_DATA_HOME/refm/blender-5.0.1`` (default ``~/.local/share/...``);
``$REFM_BLENDER_PYTHON`` names another Python that imports ``bpy``.
Blender needs these system libraries (Debian package names): libx11-6,
libxrender1, libxfixes3, libxi6, libxkbcommon0, libsm6, libgl1.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from importlib import resources
from pathlib import Path

from refm_opt.errors import InputError
from refm_opt.io.gltf_write import glb_bytes
from refm_opt.skeleton import Character, Motion, Skeleton

BPY_VERSION = "5.0.1"
SETUP_HINT = f"writing FBX needs Blender as a Python module: run `refm setup-blender` (installs bpy {BPY_VERSION} " \
             "into its own venv, about 1 GB) or set REFM_BLENDER_PYTHON"


def blender_venv() -> Path:
    """The venv ``refm setup-blender`` installs into (see the module notes)."""
    if os.environ.get("REFM_BLENDER_VENV"):
        return Path(os.environ["REFM_BLENDER_VENV"])
    data = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return data / "refm" / f"blender-{BPY_VERSION}"


def blender_python() -> Path | None:
    """The Python that runs Blender, or None when neither the env variable nor the venv provides one."""
    if os.environ.get("REFM_BLENDER_PYTHON"):
        path = Path(os.environ["REFM_BLENDER_PYTHON"])
        return path if path.is_file() else None
    path = blender_venv() / "bin" / "python"
    return path if path.is_file() else None


def blender_works(python: Path | None) -> bool:
    """Whether ``python`` imports ``bpy`` at ``BPY_VERSION``."""
    if python is None:
        return False
    probe = subprocess.run([str(python), "-c", "import bpy; print(bpy.app.version_string)"], capture_output=True,
                           text=True, timeout=120)
    return probe.returncode == 0 and probe.stdout.strip().startswith(BPY_VERSION)


def setup_blender(venv: Path | None = None) -> Path:
    """Create the venv and install ``bpy==BPY_VERSION`` into it (pip shows its progress); returns its Python."""
    venv = venv or blender_venv()
    python = venv / "bin" / "python"
    if blender_works(python if python.is_file() else None):
        return python
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "--disable-pip-version-check", f"bpy=={BPY_VERSION}"], check=True)
    if not blender_works(python):
        raise InputError(f"bpy {BPY_VERSION} was installed but does not import (missing system libraries? see "
                         "refm_opt/io/fbx_write.py)", venv)
    return python


def fbx_bytes(skeleton: Skeleton, character: Character | None = None, motion: Motion | None = None,
              timeout_s: float = 900.0) -> bytes:
    """The FBX file content of a skeleton, optional skinned character and optional motion (see the module notes)."""
    python = blender_python()
    if python is None:
        raise InputError(SETUP_HINT)
    script = resources.files("refm_opt").joinpath("io/blender/glb_to_fbx.py")
    fps = 30.0 if motion is None else motion.fps
    with tempfile.TemporaryDirectory(prefix="refm_fbx_") as tmp:
        glb, fbx = Path(tmp) / "in.glb", Path(tmp) / "out.fbx"
        glb.write_bytes(glb_bytes(skeleton, character, motion))
        done = subprocess.run([str(python), str(script), str(glb), str(fbx), repr(fps)], capture_output=True, text=True,
                              timeout=timeout_s)
        if done.returncode != 0 or not fbx.is_file():
            tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
            raise InputError(f"Blender could not write the FBX file (exit {done.returncode}): {tail[0]}")
        return fbx.read_bytes()
