"""Log download (fc_firmware.mavlink.log_service): LOG_REQUEST_LIST / LOG_REQUEST_DATA / LOG_ERASE /
LOG_REQUEST_END against a synthetic store."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as M

from fc_firmware.mavlink.log_service import DATA_LEN, LogService
from test_ftp import Log, Store

CLIENT = (255, 190)


def request_list(svc, start=0, end=0xFFFF):
    svc.handle(M.MAVLink_log_request_list_message(1, 1, start, end), CLIENT)


def download(svc, log_id=0, ofs=0, count=0xFFFFFFFF, max_bytes=1000, calls=10_000):
    svc.handle(M.MAVLink_log_request_data_message(1, 1, log_id, ofs, count), CLIENT)
    got = []
    for _ in range(calls):
        out = svc.transfers(max_bytes)
        assert len(out) <= max_bytes // DATA_LEN + 1          # bounded per call
        got += [d.msg for d in out]
        if svc.download is None:
            return got
    raise AssertionError("download did not end")


def test_no_logs_one_empty_entry():
    svc = LogService(Store([]))
    request_list(svc)
    (d,) = svc.transfers(1000)
    assert d.sender == CLIENT and d.msg.get_type() == "LOG_ENTRY" and d.msg.num_logs == 0 and d.msg.size == 0


def test_list_waits_for_the_store():
    store = Store([Log(b"a" * 500), Log(b"b" * 20, "x.ulg")], busy_for=2)
    svc = LogService(store)
    request_list(svc)
    assert store.refreshes == 1
    assert svc.transfers(1000) == [] and svc.transfers(1000) == []
    entries = [d.msg for d in svc.transfers(1000)]
    assert [(e.id, e.num_logs, e.last_log_num, e.size, e.time_utc) for e in entries] == [
        (0, 2, 1, 500, 1_700_000_000), (1, 2, 1, 20, 1_700_000_000)]
    assert svc.transfers(1000) == []                     # answered once
    request_list(svc, 1, 1)
    assert [d.msg.id for d in svc.transfers(1000)] == [1]


def test_download_whole_log_ends_with_a_short_packet():
    data = bytes(range(256)) * 40 + b"xyz"
    svc = LogService(Store([Log(data)]))
    msgs = download(svc)
    assert all(m.id == 0 for m in msgs)
    assert b"".join(bytes(m.data[:m.count]) for m in msgs) == data
    assert [m.ofs for m in msgs] == list(range(0, len(data), DATA_LEN))
    assert msgs[-1].count == len(data) % DATA_LEN


def test_download_on_a_90_byte_boundary_ends_with_an_empty_packet():
    data = b"q" * (DATA_LEN * 7)
    msgs = download(LogService(Store([Log(data)])))
    assert [m.count for m in msgs] == [DATA_LEN] * 7 + [0] and msgs[-1].ofs == len(data)


def test_range_request_stops_at_its_end():
    data = bytes(range(200)) * 20
    msgs = download(LogService(Store([Log(data)])), ofs=900, count=450)     # MAVSDK asks chunk by chunk
    assert [m.ofs for m in msgs] == [900, 990, 1080, 1170, 1260]
    assert b"".join(bytes(m.data[:m.count]) for m in msgs) == data[900:1350]


def test_request_past_the_end_or_for_no_log():
    svc = LogService(Store([Log(b"z" * 100)]))
    msgs = download(svc, ofs=100)
    assert [(m.ofs, m.count) for m in msgs] == [(100, 0)]
    svc.handle(M.MAVLink_log_request_data_message(1, 1, 5, 0, 90), CLIENT)
    (d,) = svc.transfers(1000)
    assert (d.msg.id, d.msg.count) == (5, 0) and svc.transfers(1000) == []


def test_end_and_erase_stop_the_download():
    store = Store([Log(b"w" * 10_000)])
    svc = LogService(store)
    svc.handle(M.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF), CLIENT)
    assert len(svc.transfers(300)) == 4
    svc.handle(M.MAVLink_log_request_end_message(1, 1), CLIENT)
    assert svc.transfers(300) == []
    svc.handle(M.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF), CLIENT)
    svc.handle(M.MAVLink_log_erase_message(1, 1), CLIENT)
    assert svc.transfers(300) == [] and store.files() == []
    request_list(svc)
    assert svc.transfers(300)[0].msg.num_logs == 0


def test_a_ground_stations_heartbeat_readies_the_log_store_and_nothing_else_does():
    """The converter is started when a GCS appears (its imports paid before the first log list),
    not by a vehicle's or a companion's heartbeat, and not at start."""
    from test_gcs_protocol import protocol, wire

    g = protocol()
    store = Store()
    g.serve_logs(store)
    g.handle(wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, 12, 0, 0, 0, 3)), 0)
    g.handle(wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0, 3)), 0)
    assert store.prepared == 0
    g.handle(wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3)), 10_000)
    assert store.prepared >= 1 and store.refreshes == 0


def test_the_converter_starts_without_forking_the_firmware_and_lowers_its_own_priority(tmp_path, monkeypatch):
    """The log store's converter child: spawned without a preexec_fn (one would make Python fork the
    whole firmware inside its loop, not vfork), and it runs below the firmware all the same."""
    import os
    import subprocess
    import time

    from fc_firmware.logger import log_store
    from fc_firmware.parameters.param_table import make_param_table
    from gcs_tools.ulog_converter import NICENESS

    spawned: list[dict] = []
    real_popen = subprocess.Popen

    def recording_popen(*args, **kwargs):
        spawned.append(kwargs)
        return real_popen(*args, **kwargs)

    monkeypatch.setattr(log_store.subprocess, "Popen", recording_popen)
    store = log_store.SnapshotStore(str(tmp_path / "f.tlog"), make_param_table(), lambda text: None)
    store.prepare()
    try:
        assert len(spawned) == 1 and spawned[0].get("preexec_fn") is None
        pid = store.converter._proc.pid
        deadline = time.monotonic() + 30
        while os.getpriority(os.PRIO_PROCESS, pid) != os.getpriority(os.PRIO_PROCESS, 0) + NICENESS:
            assert time.monotonic() < deadline, "the converter did not lower its priority"
            time.sleep(0.02)
    finally:
        store.close()


def test_stores_sharing_one_converter_each_get_their_own_snapshot_and_both_hear_of_its_death(tmp_path, monkeypatch):
    """An in-process fleet's log stores share one converter child: two requests in a row are answered
    in order, each store serving the snapshot of its own log; the child killed while both wait fails
    both (reported), and the next request starts it again."""
    import subprocess
    import time

    from conftest import SCENARIOS
    from fc_firmware.logger import log_store
    from fc_firmware.parameters.param_table import make_param_table
    from gcs_tools.engine import fly_inprocess
    from gcs_tools.logread import read_log
    from pyulog import ULog

    spawned = []
    real_popen = subprocess.Popen
    monkeypatch.setattr(log_store.subprocess, "Popen", lambda *a, **kw: spawned.append(a) or real_popen(*a, **kw))
    tlogs = []
    for k, duration in enumerate((0.5, 1.0)):
        tlogs.append(tmp_path / f"v{k}.tlog")
        fly_inprocess(SCENARIOS / "default.toml", str(tlogs[-1]), duration_s=duration, progress_s=1000, instance=k)
    converter = log_store.UlogConverter()
    said: list[str] = []
    stores = [log_store.SnapshotStore(str(t), make_param_table(), said.append, converter) for t in tlogs]

    def settle() -> None:
        deadline = time.monotonic() + 120
        while any(s.busy for s in stores):
            assert time.monotonic() < deadline, "no answer from the converter"
            time.sleep(0.05)
    try:
        for s in stores:
            s.refresh()
        settle()
        assert len(spawned) == 1 and not said
        for s, t in zip(stores, tlogs):
            files = s.files()
            assert len(files) == 1 and files[0].name == t.with_suffix(".ulg").name
            last_us = int(read_log(str(t)).time_us[-1])      # 0.49 s and 0.99 s: this store's own log, not the other's
            att = ULog(str(t.with_suffix(".ulg"))).get_dataset("vehicle_attitude")
            assert last_us - 50_000 <= int(att.data["timestamp"][-1]) <= last_us
        for t in tlogs:                                            # grown: both ask again, then the child dies
            with open(t, "ab") as f:
                f.write(b"\0")
        for s in stores:
            s.refresh()
        converter._proc.kill()
        settle()
        assert [s.failures for s in stores] == [1, 1] and all("stopped" in text for text in said)
        assert converter._proc is None                            # the dead child reaped, not left a zombie
        stores[0].erase()
        stores[0].refresh()                                        # started again ...
        assert len(spawned) == 2
        settle()
        assert stores[0].failures == 1 and len(stores[0].files()) == 1   # ... and it answers
    finally:
        for s in stores:
            s.close()
        converter.close()
