"""Worker processes: one fork rule, and workers that end when their parent is killed."""

import subprocess
import sys
import time

import pytest

from refm_opt.processes import fork_available, worker_context

PARENT = r"""
import multiprocessing, os, sys, time
from refm_opt.processes import exit_with_parent

def work():
    exit_with_parent(poll_s=0.05)
    time.sleep(60)

if __name__ == "__main__":
    p = multiprocessing.get_context("spawn").Process(target=work)
    p.start()
    print(p.pid, flush=True)
    time.sleep(1.0)
    os._exit(0)  # no clean-up: as after SIGKILL
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as fh:
            return "State:\tZ" not in fh.read()
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_worker_ends_when_its_parent_dies_without_clean_up(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60, check=True)
    pid = int(out.stdout.split()[0])
    deadline = time.time() + 10.0
    while _alive(pid) and time.time() < deadline:
        time.sleep(0.05)
    assert not _alive(pid), "the orphaned worker is still running"


def test_fork_rule_and_context_agree():
    assert worker_context().get_start_method() == ("fork" if fork_available() else "spawn")
