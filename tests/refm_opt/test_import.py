import subprocess
import sys


def test_refm_opt_imports_no_torch():
    code = (
        "import sys, refm_opt, refm_opt.cli, refm_opt.pipeline, refm_opt.io.bvh, refm_opt.io.gltf_read, "
        "refm_opt.io.gltf_write, refm_opt.characters.mpfb2, refm_opt.facing, refm_opt.energy.functions;"
        "refm_opt.cli.build_parser();"
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
