"""Child process of the full-disk test: the file-size limit (RLIMIT_FSIZE) makes writes fail with EFBIG, as a
full disk fails them with ENOSPC. Records until the writer reports the failure, prints the error's first line and
the counts durable before it, and exits 0 only if the failure came as a RecordingError.

Usage: ``python full_disk_child.py OUT.mcap LIMIT_BYTES``.
"""

from __future__ import annotations

import resource
import signal
import sys

import numpy as np

from sonorepro.recording import RecordingError, RecordingWriter


def main() -> int:
    out, limit = sys.argv[1], int(sys.argv[2])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # fail the write with EFBIG instead of killing the process
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    rng = np.random.default_rng(0)
    writer = RecordingWriter(out, {"kind": "demonstration", "patient": "FULL-01"}, fsync_interval_s=0.05)
    durable = 0
    try:
        for i in range(1_000_000):
            writer.write_wrench(1_000_000 * (i + 1), [float(i), 0.0, 0.0], [0.0, 0.0, 0.0], "sensor")
            if i % 40 == 0:
                writer.write_image(1_000_000 * (i + 1), rng.integers(0, 256, (64, 64), dtype=np.uint8), (0.1, 0.1))
            if i % 500 == 0:
                writer.flush()
                durable = writer.durable_counts["/wrench"]
    except RecordingError as exc:
        print(f"durable {durable}")
        print(f"error {str(exc).splitlines()[0]}")
        try:
            writer.close()
        except RecordingError:
            print("close refused")
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
