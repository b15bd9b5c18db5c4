"""The allocator policy keeps freed large buffers: counted in page faults, not in time.

Each case runs in a fresh interpreter (the policy is process-wide and cannot be undone): it
allocates three 4 MB buffers (a fusion tick's: the 2000 x 2000 costmap, msgpack's buffer, the
encoded bytes), frees them, 30 times, and counts the minor page faults the kernel reports
(``getrusage``). With glibc's defaults the 12 MB freed at the top of the heap exceed its trim
threshold (twice the 4 MB mmap threshold it adapted to) and go back to the kernel, so every
round zero-fills them again page by page: about 30 x 3 x 1024 faults. With the policy the heap
keeps them and the rounds after the warm-up fault no page.
"""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import resource, sys
from navpatch.shared.memory import retain_freed_memory
applied = retain_freed_memory() if sys.argv[1] == "on" else None
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
before = 0
for i in range(31):
    if i == 1:  # the first round is the warm-up: it faults in the heap it then keeps
        before = faults()
    # a tick's buffers: the composed costmap, msgpack's buffer, the encoded bytes
    bufs = [bytearray(4 << 20) for _ in range(3)]  # zero-filled: every page is touched
    del bufs
print(applied, faults() - before)
"""

PAGES_PER_BUFFER = (4 << 20) // 4096


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True, check=True
    ).stdout.split()
    return out[0], int(out[1])


def test_policy_keeps_freed_buffers_mapped():
    applied, with_policy = _faults("on")
    _, defaults = _faults("off")
    assert applied == "True"
    # glibc's defaults: most rounds fault in (nearly) all of their buffers' pages
    assert defaults > 20 * 3 * PAGES_PER_BUFFER
    # the policy: the freed buffers are reused, so less than one buffer's pages fault
    assert with_policy < PAGES_PER_BUFFER
