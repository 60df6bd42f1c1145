"""Child process of the crash test: records until it is killed, printing what it wrote and what was durable.

Usage: ``python crash_child.py OUT.mcap FSYNC_INTERVAL_S``. Paced in real time at about 1 kHz wrench and 25 fps
images. Sample i has force (i, -i, i/1000) so the parent can check every recovered value. Every 10 ms it prints
``written <n_wrench> <n_images> durable <n_wrench> <n_images> at <time.monotonic()>`` (durable: the counts at
the writer's last fsync; the monotonic clock is system-wide, so the parent can compare it with its own).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from sonorepro.recording import RecordingWriter


def main() -> None:
    out, interval = sys.argv[1], float(sys.argv[2])
    metadata = {"kind": "demonstration", "patient": "CRASH-01", "source": "sim", "wrench_frame": "sensor"}
    writer = RecordingWriter(out, metadata, fsync_interval_s=interval)
    rng = np.random.default_rng(0)
    i = images = 0
    start = time.monotonic()
    while True:
        for _ in range(10):
            writer.write_wrench(1_000_000 * (i + 1), [float(i), float(-i), i / 1000.0], [0.0, 0.0, 0.0], "sensor")
            i += 1
        if i % 40 == 0:
            frame = np.full((64, 64), images % 256, dtype=np.uint8) ^ rng.integers(0, 2, (64, 64), dtype=np.uint8)
            writer.write_image(1_000_000 * i, frame, (0.15, 0.15))
            images += 1
        durable = writer.durable_counts
        line = f"written {i} {images} durable {durable['/wrench']} {durable['/ultrasound']} at {time.monotonic()!r}"
        print(line, flush=True)
        time.sleep(max(0.0, start + i / 1000.0 - time.monotonic()))


if __name__ == "__main__":
    main()
