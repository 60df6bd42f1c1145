"""Sending completed scans to the real Orthanc (service level, SQLite and PostgreSQL): both transports store the
image and the SR, which QIDO-RS then finds; a repeat sends nothing twice; a PACS that is down fails each attempt
in words and is retried with growing waits until it is back, losing nothing; a PACS that refuses, or stays down,
fails the send with the reason; every request, success and failure is in the audit trail."""

from __future__ import annotations

import socket
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from sonorepro.context import ServerContext, build_context
from sonorepro.services import users
from sonorepro.services.dicom.study import scan_uid
from sonorepro.services.errors import ConflictError, InvalidInputError
from sonorepro.services.pacs import create_node, list_sends, queue_auto_sends, request_send, update_node
from sonorepro.services.pacs.job import backoff_s
from sonorepro.services.pacs.nodes import ping_node
from sonorepro.settings import Settings
from sonorepro.store.models import AuditEntry, Job, PacsNode, PacsSend, Scan, User

from ...pacs_host import AE_TITLE, DICOM_PORT, FAST_RETRY, HTTP_PORT, PACS_PASSWORD, PACS_USER, OrthancPacs
from ..conftest import PASSWORD, make_settings
from .conftest import completed_scan, scan_uids


@dataclass
class Pacs:
    """A server's parts with its embedded job worker running, a clinician and an admin, and the Orthanc."""

    context: ServerContext
    clinician: User
    admin: User
    orthanc: OrthancPacs
    folder: Path

    def scan(self) -> Scan:
        with self.context.sessions() as db:
            return completed_scan(db, self.context.blobs, self.clinician, self.folder)

    def node(self, transport: str = "dicomweb", **values: Any) -> PacsNode:
        base: dict[str, Any] = (
            {"url": self.orthanc.dicomweb_url, "username": PACS_USER, "password": PACS_PASSWORD}
            if transport == "dicomweb"
            else {"host": self.orthanc.address, "port": DICOM_PORT, "called_ae": AE_TITLE, "calling_ae": "SRPTEST"}
        )
        with self.context.sessions() as db:
            return create_node(
                db, self.admin, {"name": f"{transport}-{uuid.uuid4().hex[:6]}", "transport": transport,
                                 **base, **values}
            )  # fmt: skip

    def send(self, scan_id: uuid.UUID, node_id: uuid.UUID) -> PacsSend:
        with self.context.sessions() as db:
            return request_send(db, self.context.queue, self.clinician, scan_id, node_id).send

    def current(self, send_id: uuid.UUID) -> PacsSend:
        with self.context.sessions() as db:
            send = db.get(PacsSend, send_id)
            assert send is not None
            db.expunge(send)
            return send

    def wait(self, send_id: uuid.UUID, done: Callable[[PacsSend], bool], timeout_s: float = 60.0) -> PacsSend:
        deadline = time.monotonic() + timeout_s
        while True:
            send = self.current(send_id)
            if done(send):
                return send
            assert time.monotonic() < deadline, f"send stuck: {send.status} {send.attempts} {send.last_error}"
            time.sleep(0.05)

    def audit(self, scan_id: uuid.UUID) -> list[AuditEntry]:
        with self.context.sessions() as db:
            return list(
                db.scalars(select(AuditEntry).where(AuditEntry.object_id == str(scan_id)).order_by(AuditEntry.seq))
            )


def _final(send: PacsSend) -> bool:
    return send.status in ("stored", "failed")


def _start(settings: Settings, orthanc: OrthancPacs, folder: Path) -> Iterator[Pacs]:
    context = build_context(settings)
    context.queue.start()
    try:
        with context.sessions() as db:
            clinician = users.create_user(db, None, "clinician-user", PASSWORD, "clinician")
            admin = users.create_user(db, None, "admin-user", PASSWORD, "admin")
        yield Pacs(context, clinician, admin, orthanc, folder)
    finally:
        context.stop()


@pytest.fixture
def pacs(tmp_path: Path, database_url: str, pacs_up: OrthancPacs) -> Iterator[Pacs]:
    yield from _start(make_settings(tmp_path / "data", database_url, **FAST_RETRY), pacs_up, tmp_path)


@pytest.mark.parametrize("transport", ["dicomweb", "dimse"])
def test_a_send_stores_the_image_and_the_sr_where_qido_rs_finds_them(pacs: Pacs, transport: str) -> None:
    scan = pacs.scan()
    study, instances = scan_uids(scan.id)
    node = pacs.node(transport)
    send = pacs.wait(pacs.send(scan.id, node.id).id, _final)
    assert (send.status, send.last_error, send.attempts) == ("stored", None, 1)
    assert set(send.stored_uids) == instances
    assert send.stored_at is not None
    assert len(pacs.orthanc.studies(study)) == 1
    assert pacs.orthanc.instances(study) == instances
    actions = [(e.action, e.actor_name, e.patient_code) for e in pacs.audit(scan.id)]
    code = actions[0][2]
    assert actions == [("pacs.send.request", "clinician-user", code), ("pacs.send.stored", "system", code)]
    assert code is not None
    assert code.startswith("P-")


def test_a_second_send_answers_with_the_stored_one_and_stores_nothing_new(pacs: Pacs) -> None:
    scan = pacs.scan()
    node = pacs.node("dimse")
    first = pacs.wait(pacs.send(scan.id, node.id).id, _final)
    assert first.status == "stored"
    count = pacs.orthanc.instance_count()
    with pacs.context.sessions() as db:
        again = request_send(db, pacs.context.queue, pacs.clinician, scan.id, node.id)
        jobs = db.scalars(select(Job).where(Job.kind == "pacs.send")).all()
        sends = db.scalars(select(PacsSend).where(PacsSend.scan_id == scan.id)).all()
    assert (again.queued, again.send.id, again.send.status) == (False, first.id, "stored")
    assert len(jobs) == 1
    assert len(sends) == 1
    assert pacs.orthanc.instance_count() == count
    assert [e.action for e in pacs.audit(scan.id)] == ["pacs.send.request", "pacs.send.stored"]


def test_an_instance_a_failed_send_stored_is_not_sent_again(pacs: Pacs) -> None:
    """A send that stored the image before it failed, asked for again, sends only the SR (on the same row)."""
    scan = pacs.scan()
    study, _ = scan_uids(scan.id)
    node = pacs.node("dicomweb")
    pacs.orthanc.delete_study(study)
    with pacs.context.sessions() as db:
        image_uid = scan_uid(scan.id, "image")
        db.add(PacsSend(scan_id=scan.id, node_id=node.id, status="failed", attempts=3, stored_uids=[image_uid]))
        db.commit()
    send = pacs.wait(pacs.send(scan.id, node.id).id, _final)
    assert send.status == "stored"
    with pacs.context.sessions() as db:
        job = db.get(Job, send.job_id)
        assert job is not None
        sent = job.result["sent"]
    assert image_uid not in sent
    assert len(sent) == 1
    assert pacs.orthanc.instances(study) == set(send.stored_uids) - {image_uid}


def test_a_pacs_that_is_down_is_retried_with_backoff_and_the_send_completes_once_it_is_back(pacs: Pacs) -> None:
    scan = pacs.scan()
    study, instances = scan_uids(scan.id)
    node = pacs.node("dicomweb")
    pacs.orthanc.delete_study(study)
    pacs.orthanc.stop()
    send_id = pacs.send(scan.id, node.id).id
    seen: list[PacsSend] = []
    deadline = time.monotonic() + 30
    while len({s.attempts for s in seen if s.status == "queued" and s.attempts}) < 3:
        state = pacs.current(send_id)
        assert state.status != "failed", state.last_error
        seen.append(state)
        assert time.monotonic() < deadline, "no three failed attempts"
        time.sleep(0.02)
    failed = pacs.current(send_id)
    assert failed.status == "queued"
    assert failed.next_attempt_at is not None
    assert "could not be reached" in (failed.last_error or ""), failed.last_error
    assert f"of {FAST_RETRY['pacs_max_attempts']} failed" in (failed.last_error or "")
    assert "next attempt in" in (failed.last_error or "")
    with pacs.context.sessions() as db:
        job = db.get(Job, failed.job_id)
        assert job is not None
        assert job.not_before is not None
    pacs.orthanc.start()
    stored = pacs.wait(send_id, _final)
    assert stored.status == "stored", stored.last_error
    assert stored.attempts > 3
    assert pacs.orthanc.instances(study) == instances == set(stored.stored_uids)
    assert [e.action for e in pacs.audit(scan.id)] == ["pacs.send.request", "pacs.send.stored"]


def test_the_waits_double_up_to_their_limit() -> None:
    settings = Settings(pacs_retry_base_s=2, pacs_retry_max_s=30)
    assert [backoff_s(settings, n) for n in range(1, 7)] == [2, 4, 8, 16, 30, 30]


def test_a_pacs_that_stays_down_fails_the_send_after_its_attempts_with_the_reason(
    tmp_path: Path, database_url: str, pacs_up: OrthancPacs
) -> None:
    settings = make_settings(tmp_path / "data", database_url, **{**FAST_RETRY, "pacs_max_attempts": 3})
    for pacs in _start(settings, pacs_up, tmp_path):
        scan = pacs.scan()
        node = pacs.node("dimse", port=DICOM_PORT + 1)  # nothing listens there
        send = pacs.wait(pacs.send(scan.id, node.id).id, _final)
        assert (send.status, send.attempts) == ("failed", 3)
        assert send.last_error is not None
        assert send.last_error.startswith("gave up after 3 attempts: DIMSE ORTHANC@"), send.last_error
        assert "could not be reached" in send.last_error
        entries = pacs.audit(scan.id)
        assert [e.action for e in entries] == ["pacs.send.request", "pacs.send.failed"]
        assert entries[1].new_value is not None
        assert entries[1].new_value["error"] == send.last_error
        # The send is failed by its job's handler, which then raises; the worker marks the job a moment later.
        deadline = time.monotonic() + 10
        while True:
            with pacs.context.sessions() as db:
                job = db.get(Job, send.job_id)
                assert job is not None
                if job.status != "running" or time.monotonic() > deadline:
                    break
            time.sleep(0.05)
        assert job.status == "failed"


def test_a_pacs_that_refuses_the_password_fails_at_once_and_the_password_is_in_no_record(pacs: Pacs) -> None:
    scan = pacs.scan()
    node = pacs.node("dicomweb", password="not-the-password")
    send = pacs.wait(pacs.send(scan.id, node.id).id, _final)
    assert (send.status, send.attempts) == ("failed", 1)
    assert "refused the credentials (HTTP 401)" in (send.last_error or ""), send.last_error
    with pacs.context.sessions() as db:
        trail = [str(e.new_value) + str(e.old_value) for e in db.scalars(select(AuditEntry))]
        jobs = [str(j.error) + j.message + str(j.result) for j in db.scalars(select(Job))]
    assert not any("not-the-password" in text for text in trail + jobs)
    assert any("'password_set': True" in text for text in trail)


def test_auto_send_queues_a_completed_scan_for_the_nodes_that_ask_for_it(pacs: Pacs) -> None:
    auto = pacs.node("dimse", auto_send=True)
    pacs.node("dicomweb")  # not automatic
    off = pacs.node("dicomweb", auto_send=True, enabled=False)
    scan = pacs.scan()
    with pacs.context.sessions() as db:
        queued = queue_auto_sends(db, scan.id)
        assert queue_auto_sends(db, scan.id) == []  # a second call queues nothing more
    assert [s.node_id for s in queued] == [auto.id]
    send = pacs.wait(queued[0].id, _final)
    assert send.status == "stored"
    assert send.requested_by_id is None
    with pacs.context.sessions() as db:
        assert [s.node_id for s in list_sends(db, scan.id)] == [auto.id]
        assert off.id not in {s.node_id for s in list_sends(db, scan.id)}
    request = pacs.audit(scan.id)[0]
    assert (request.action, request.actor_name) == ("pacs.send.request", "system")
    assert "auto_send" in request.reason


def test_a_scan_not_completed_or_a_disabled_node_is_refused_in_words(pacs: Pacs) -> None:
    scan = pacs.scan()
    node = pacs.node("dimse")
    with pacs.context.sessions() as db:
        db.get_one(Scan, scan.id).status = "aborted"
        db.commit()
        with pytest.raises(ConflictError, match="is aborted; only a completed scan is sent"):
            request_send(db, pacs.context.queue, pacs.clinician, scan.id, node.id)
        update_node(db, pacs.admin, node.id, {"enabled": False})
        db.get_one(Scan, scan.id).status = "completed"
        db.commit()
        with pytest.raises(ConflictError, match="is disabled") as refused:
            request_send(db, pacs.context.queue, pacs.clinician, scan.id, node.id)
        assert refused.value.field == "node_id"


def test_a_ping_says_in_words_whether_the_pacs_answers(pacs: Pacs) -> None:
    with pacs.context.sessions() as db:
        for node, expected in (
            (pacs.node("dimse"), (True, "answered a C-ECHO")),
            (pacs.node("dicomweb"), (True, "answered a QIDO-RS query")),
            (pacs.node("dimse", port=DICOM_PORT + 1), (False, "could not be reached")),
            (pacs.node("dicomweb", password="wrong"), (False, "refused the credentials")),
        ):
            ok, words = ping_node(db, node.id, timeout_s=5)
            assert (ok, expected[1] in words) == (expected[0], True), words


@pytest.mark.parametrize(
    ("values", "field", "words"),
    [
        ({"transport": "dicomweb", "url": "pacs.example.org"}, "url", "http(s)://host"),
        ({"transport": "ftp"}, "transport", "'dicomweb' (STOW-RS) or 'dimse'"),
        ({"transport": "dimse", "host": "pacs", "port": 70000, "called_ae": "X"}, "port", "1 to 65535"),
        ({"transport": "dimse", "host": "pacs", "port": 104}, "called_ae", "needed for a DIMSE node"),
        ({"transport": "dimse", "host": "pacs", "port": 104, "called_ae": "A\\B"}, "called_ae", "backslash"),
        ({"transport": "dimse", "host": "p", "port": 104, "called_ae": "X", "url": "http://x"}, "url", "not a set"),
        ({"transport": "dicomweb", "url": "http://x/dw", "password": "p"}, "username", "needs a username"),
    ],
)
def test_a_node_with_a_wrong_setting_is_refused_naming_the_field(
    context: ServerContext, values: dict[str, Any], field: str, words: str
) -> None:
    with context.sessions() as db:
        admin = users.create_user(db, None, "admin-user", PASSWORD, "admin")
        with pytest.raises(InvalidInputError) as refused:
            create_node(db, admin, {"name": "Radiology", **values})
    assert refused.value.field == field
    assert words in refused.value.detail


@pytest.mark.parametrize(
    ("values", "words"),
    [
        ({"pacs_retry_base_s": 10, "pacs_retry_max_s": 5}, "SONOREPRO_PACS_RETRY_MAX_S=5 is below"),
        ({"pacs_retry_base_s": 0}, "greater than or equal to 0.05"),
        ({"pacs_max_attempts": 0}, "greater than or equal to 1"),
        ({"pacs_max_attempts": 51}, "less than or equal to 50"),
    ],
)
def test_backoff_settings_out_of_their_range_are_refused(values: dict[str, float], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        Settings(**values)  # type: ignore[arg-type]


def test_the_test_pacs_listens_only_in_its_own_namespace(pacs_up: OrthancPacs) -> None:
    """Orthanc listens on every address of its namespace, none of this host's: not even loopback answers here."""
    for port in (HTTP_PORT, DICOM_PORT):
        with socket.socket() as probe:
            probe.settimeout(2)
            assert probe.connect_ex(("127.0.0.1", port)) != 0, f"something answers on 127.0.0.1:{port}"
