"""Recording throughput: how fast ``RecordingWriter`` takes each stream, and how long a 20 s demonstration takes
to write and to read back.

Run: ``.venv/bin/python benchmarks/recording.py`` (add ``--seconds 5`` for a quicker run). Prints samples/s per
stream written alone, then a full 20 s demonstration (wrench 1 kHz, pose 120 Hz, 256x256 frames at 25 fps) and a
20 s follow-up scan (plus robot and control at 500 Hz): write time, the multiple of real time, file size, MB/s,
and read times (arrays, then every frame decoded).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sonorepro.recording import RecordingWriter, read_recording

METADATA = {"kind": "demonstration", "patient": "BENCH-01", "source": "sim"}
Q = np.array([1.0, 0.0, 0.0, 0.0])


def speckle_frames(n: int, rng: np.random.Generator) -> np.ndarray:
    """Rayleigh speckle with a dark 'vessel' and depth attenuation: compresses about as a B-mode image does."""
    import cv2

    rows = np.linspace(1.0, 0.3, 256)[:, None]
    frames = np.empty((n, 256, 256), dtype=np.uint8)
    yy, xx = np.mgrid[:256, :256]
    lumen = (yy - 120) ** 2 + (xx - 128) ** 2 < 30**2
    for i in range(n):
        img = rng.rayleigh(50.0, (256, 256)) * rows
        img[lumen] *= 0.1
        frames[i] = cv2.GaussianBlur(np.clip(img, 0, 255).astype(np.uint8), (3, 3), 0)
    return frames


def timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def cpu_timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall s, CPU s of the whole process: the caller and the recording's disk thread). On a shared machine the
    CPU figure is the stable one."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def per_stream(folder: Path, n: int, frames: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    force = rng.normal(size=(n, 3))
    writers: dict[str, Callable[[RecordingWriter, int], None]] = {
        "wrench": lambda w, i: w.write_wrench(i + 1, force[i], force[i], "sensor"),
        "pose": lambda w, i: w.write_pose(i + 1, force[i], Q, True),
        "robot": lambda w, i: w.write_robot(i + 1, force[i], Q, force[i], force[i], np.zeros(6), "running"),
        "control": lambda w, i: w.write_control(
            i + 1,
            contact_force=1.0,
            target_force=2.0,
            target_std=0.1,
            progress=0.5,
            commanded_position=force[i],
            commanded_orientation_wxyz=Q,
        ),
        "image": lambda w, i: w.write_image(i + 1, frames[i % len(frames)], (0.15, 0.15)),
    }
    print("stream alone   caller us/sample   end-to-end samples/s   CPU us/sample (incl. close)")
    for name, write in writers.items():
        count = n if name != "image" else max(50, n // 40)
        path = folder / f"{name}.mcap"
        caller = 0.0

        def run(write=write, count=count, path=path) -> None:
            nonlocal caller
            w = RecordingWriter(path, METADATA)
            caller = timed(lambda: [write(w, i) for i in range(count)])
            w.close()

        wall, cpu = cpu_timed(run)
        print(f"  {name:<12} {caller / count * 1e6:14.1f} {count / wall:22,.0f} {cpu / count * 1e6:18.1f}")


def session(folder: Path, name: str, seconds: float, frames: np.ndarray, *, replay: bool) -> None:
    rng = np.random.default_rng(2)
    n_w = int(1000 * seconds)
    force = rng.normal(size=(n_w, 3))
    path = folder / f"{name}.mcap"
    metadata = dict(METADATA, kind="scan" if replay else "demonstration")

    def write() -> None:
        with RecordingWriter(path, metadata) as w:
            for i in range(n_w):  # 1 ms ticks on one clock, as a capture would deliver them
                t = 1_000_000 * (i + 1)
                w.write_wrench(t, force[i], force[i], "sensor")
                if i % 8 == 0:
                    w.write_pose(t, force[i], Q, True)
                if i % 40 == 0:
                    w.write_image(t, frames[(i // 40) % len(frames)], (0.15, 0.15))
                if replay and i % 2 == 0:
                    w.write_robot(t, force[i], Q, force[i], force[i], np.zeros(6), "running")
                    w.write_control(
                        t,
                        contact_force=1.0,
                        target_force=2.0,
                        target_std=0.1,
                        progress=i / n_w,
                        commanded_position=force[i],
                        commanded_orientation_wxyz=Q,
                    )

    write_s, write_cpu = cpu_timed(write)
    size_mb = path.stat().st_size / 1e6
    rec = None

    def read() -> None:
        nonlocal rec
        rec = read_recording(path)

    read_s = timed(read)
    assert rec is not None
    decode_s = timed(lambda: rec.images.frames)
    print(
        f"{name:<12} {seconds:.0f} s: write {write_s:6.2f} s wall, {write_cpu:5.2f} s CPU "
        f"({seconds / write_cpu:5.1f}x real time on one core), "
        f"{size_mb:6.1f} MB ({size_mb / write_s:5.1f} MB/s), read {read_s:5.2f} s + decode {len(rec.images)} "
        f"frames {decode_s:5.2f} s"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the simulated session (s)")
    args = parser.parse_args()
    frames = speckle_frames(25, np.random.default_rng(0))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        per_stream(folder, 20_000, frames)
        session(folder, "demonstration", args.seconds, frames, replay=False)
        session(folder, "scan", args.seconds, frames, replay=True)


if __name__ == "__main__":
    main()
