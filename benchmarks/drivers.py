"""Driver hot paths against their line rates: the HEX 12 parser, one UR servo tick, one Clarius frame decode.

Run: ``.venv/bin/python benchmarks/drivers.py``. Prints the HEX 12 parser's frames/s (the sensor sends 1,000/s,
56 kB/s at 2 Mbaud) and the cost of a resync, the UR driver's own time per ``servo_pose`` on the faithful fake
controller (the tick is 2,000 us at 500 Hz), and the grey decode of a 640x480 BGRA Cast frame (a frame every
33,000-50,000 us at 20-30 fps), each as the median of several repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from sonorepro.hardware.drivers.clarius import decode_processed_image
from sonorepro.hardware.drivers.hex12 import FRAME_BYTES, Hex12Parser, encode_frame
from sonorepro.hardware.drivers.testing import FakeURController
from sonorepro.hardware.drivers.ur_rtde import UR5eRobot
from sonorepro.hardware.interfaces import Pose


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def hex12(n_frames: int, repeats: int) -> None:
    rng = np.random.default_rng(0)
    stream = b"".join(
        encode_frame(list(rng.normal(0, 1, 3)), list(rng.normal(0, 10, 3)), 30.0 + i * 1e-4) for i in range(n_frames)
    )
    chunks = [stream[i : i + 4096] for i in range(0, len(stream), 4096)]

    def parse(data: list[bytes]) -> None:
        parser = Hex12Parser()
        for chunk in data:
            parser.feed(chunk)

    t = median_time(lambda: parse(chunks), repeats)
    print(f"hex12 parser: {n_frames / t:,.0f} frames/s ({len(stream) / t / 1e6:.1f} MB/s), line rate 1,000 frames/s")
    # One lost byte every 100 frames: the re-lock search runs 1 % of the time.
    damaged = bytearray(stream)
    for k in range(n_frames // 100 - 1, 0, -1):
        del damaged[k * 100 * FRAME_BYTES + 5]
    damaged_chunks = [bytes(damaged[i : i + 4096]) for i in range(0, len(damaged), 4096)]
    t = median_time(lambda: parse(damaged_chunks), repeats)
    print(f"hex12 parser, a lost byte every 100 frames: {n_frames / t:,.0f} frames/s")


def ur_servo(n_ticks: int, repeats: int) -> None:
    controller = FakeURController()
    robot = UR5eRobot(
        "192.0.2.10", control_factory=controller.RTDEControlInterface, receive_factory=controller.RTDEReceiveInterface
    )
    robot.connect()
    orientation = np.array([0.0, 1.0, 0.0, 0.0])
    targets = [Pose(position=np.array([0.4 + 1e-5 * k, 0.0, 0.3]), orientation=orientation) for k in range(n_ticks)]

    def stream() -> None:
        for target in targets:
            robot.servo_pose(target)
        controller.calls.clear()

    t = median_time(stream, repeats)
    robot.disconnect()
    print(f"ur5e servo_pose (driver + fake): {t / n_ticks * 1e6:,.1f} us per tick of 2,000 us")


def clarius(repeats: int) -> None:
    bgra = np.random.default_rng(0).integers(0, 256, (480, 640, 4), dtype=np.uint8).tobytes()
    t = median_time(lambda: decode_processed_image(bgra, 640, 480, len(bgra)), repeats)
    print(f"clarius decode 640x480 BGRA -> grey: {t * 1e6:,.0f} us per frame (on the library's thread)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    hex12(20_000, args.repeats)
    ur_servo(2_000, args.repeats)
    clarius(args.repeats * 4)


if __name__ == "__main__":
    main()
