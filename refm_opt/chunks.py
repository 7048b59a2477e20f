"""Frame chunks: long clips are processed a bounded number of frames at a time.

Operations that are independent per frame (kinematics, Euler conversion,
slerp) over a 144k-frame clip of a 141-joint rig would otherwise hold several
(T, J, 4) float64 temporaries at once (650 MB each); done by chunks of
``FRAME_CHUNK`` frames into one preallocated output, their memory is the
output's plus a few MB, and their results are bit-identical.
"""

from __future__ import annotations

from collections.abc import Iterator

FRAME_CHUNK = 2048


def frame_chunks(num_frames: int, size: int | None = None) -> Iterator[tuple[int, int]]:
    """Half-open ranges ``(a, b)`` of at most ``size`` (default ``FRAME_CHUNK``) frames covering ``range(num_frames)``."""
    size = size or FRAME_CHUNK
    for a in range(0, num_frames, size):
        yield a, min(num_frames, a + size)
