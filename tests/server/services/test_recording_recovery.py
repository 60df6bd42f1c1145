"""A live take whose server dies mid-recording survives: at the next start it is recovered up to its last durable
second and offered for review, never silently deleted."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
import uuid

from sqlalchemy import select

from sonorepro.recording import read_recording
from sonorepro.store.models import RecordingSession, User

from ..conftest import Server

# A writer that keeps recording until it is killed; it prints how many seconds it has made durable.
CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from sonorepro.recording import RecordingWriter
    writer = RecordingWriter(sys.argv[1], {"kind": "demonstration", "patient": "P"}, fsync_interval_s=0.2)
    t0 = time.monotonic_ns()
    for i in range(100_000):
        t = t0 + i * 1_000_000
        writer.write_wrench(t, [0.0, 0.0, -6.0], [0.0, 0.0, 0.0], "sensor")
        if i % 10 == 0:
            writer.write_pose(t, [0.1, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0], True)
        if i == 1500:
            writer.flush()
            print("durable", flush=True)
        time.sleep(0.0002)
    """
)


def test_a_take_left_running_by_a_dead_server_is_recovered_for_review(server: Server) -> None:
    patient = server.new_patient("sonographer")
    manager = server.context.recordings
    with server.context.sessions() as db:
        author = db.scalars(select(User).where(User.role == "sonographer")).first()
        assert author is not None
        row = RecordingSession(patient_id=uuid.UUID(patient), robot="sim", scenario="standard", created_by_id=author.id)
        db.add(row)
        db.commit()
        recording_id = row.id
    path = manager._file(recording_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "durable"
    time.sleep(0.3)
    child.kill()  # SIGKILL: no close, no summary
    child.wait()

    assert manager.recover_interrupted() == 1

    with server.context.sessions() as db:
        recovered = db.get(RecordingSession, recording_id)
        assert recovered is not None
        assert recovered.status == "stopped"
        assert recovered.error is not None
        assert "recovered" in recovered.error
        assert recovered.quality is not None
        assert recovered.quality["contact"]
        assert recovered.quality["duration_s"] >= 1.4
    recording = read_recording(path)
    assert recording.recovered
    assert len(recording.wrench) >= 1500
    answer = server.client.get(f"/api/v1/recordings/{recording_id}", headers=server.auth("sonographer"))
    assert answer.status_code == 200
    assert answer.json()["status"] == "stopped"
