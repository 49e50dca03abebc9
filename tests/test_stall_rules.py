"""The real-time rules on synthetic time: a plant gap (stall or loss), the plant's answer gap, the GCS budget."""
from types import SimpleNamespace

from fc_firmware.logger.loop_stats import Ring
from fc_firmware.mavlink.rx_budget import RxBudget
from fc_firmware.commander.plant_watch import (FIRST_SAMPLE_REPORT_S, Gap, LossAction, PlantWatch, Queued,
                                              batch_roles, loss_action)
from sitl_plant.actuator_watch import ActuatorWatch

MS = 1e-3


def test_a_short_gap_is_a_stall_ridden_out_and_a_long_one_a_loss_once():
    w = PlantWatch(report_s=0.1)
    w.heard(0.0)
    assert w.check(0.05, 1.0).gap is Gap.NONE
    first = w.check(0.15, 1.0)
    assert first.gap is Gap.STALL and first.report and not first.lost_now
    assert not w.check(0.16, 1.0).report                      # reported once per interval, rate-limited
    lost = w.check(1.0, 1.0)
    assert lost.gap is Gap.LOST and lost.lost_now and lost.report
    assert not w.check(1.5, 1.0).lost_now and w.check(1.5, 1.0).gap is Gap.LOST    # the action is due once
    assert w.heard(1.6) == 1.6 and w.losses == 1 and w.stalls == 1                 # the gap that ended
    assert w.check(1.65, 1.0).gap is Gap.NONE


def test_the_wait_for_a_sessions_first_sample_is_neither_stall_nor_loss_and_reported_rarely():
    w = PlantWatch(report_s=0.1)
    w.check(10.0, 1.0)                                   # connected at 10 s: the wait starts
    steps = [w.check(10.0 + k * 0.05, 1.0) for k in range(1, 401)]     # 20 s held, checked every 50 ms
    assert all(s.gap is Gap.FIRST and not s.lost_now for s in steps)
    reported = [round(s.silent_s, 2) for s in steps if s.report]
    assert reported == [FIRST_SAMPLE_REPORT_S * k for k in range(1, 5)]     # one line every few seconds
    assert w.stalls == 0 and w.losses == 0
    assert w.heard(30.5) is None and w.first_wait_s == 20.5 and w.first_wait_reported
    # from the first sample on, today's rules: a gap of COM_PLANT_LOSS_T is a loss
    assert w.check(30.55, 1.0).gap is Gap.NONE
    stall = w.check(30.7, 1.0)
    assert stall.gap is Gap.STALL and stall.report and w.stalls == 1
    assert w.check(31.5, 1.0).lost_now and w.losses == 1


def test_a_new_session_waits_for_its_first_sample_again():
    w = PlantWatch(report_s=0.1)
    w.check(0.0, 1.0)
    w.heard(0.01)
    assert not w.first_wait_reported                     # a short wait: not worth a line
    w.check(2.0, 1.0)                                    # the plant went away: lost
    w.reset()                                            # a new session
    w.check(3.0, 1.0)
    assert w.check(5.0, 1.0).gap is Gap.FIRST and w.losses == 1


def test_a_gap_under_the_report_time_is_not_reported_when_it_ends():
    w = PlantWatch(report_s=0.1)
    w.heard(0.0)
    w.check(0.05, 1.0)
    assert w.heard(0.06) is None and w.stalls == 0


def test_the_first_report_then_every_tenth_interval():
    w = PlantWatch(report_s=0.1)
    w.heard(0.0)
    reports = [t for t in range(1, 300) if w.check(t * 10 * MS + 1e-6, 100.0).report]
    assert reports == [10, 100, 200]


def test_the_loss_action_never_disarms_in_the_air():
    for act in (0, 1, 2):
        assert loss_action(armed=True, landed=False, act=act) is not LossAction.DISARM
    assert loss_action(True, False, 2) is LossAction.LAND and loss_action(True, False, 1) is LossAction.HOLD
    assert loss_action(True, False, 0) is LossAction.WARN
    assert loss_action(True, True, 2) is LossAction.DISARM and loss_action(False, False, 2) is LossAction.NONE


A, E, D, M = Queued.ANSWER, Queued.ESTIMATE, Queued.DROP, Queued.MESSAGE


def test_of_the_samples_queued_after_a_stall_every_tick_is_estimated_and_only_the_newest_answered():
    kinds = ["HIL_STATE_QUATERNION", "HIL_GPS", "HIL_SENSOR", "HIL_STATE_QUATERNION", "HIL_SENSOR", "STATUSTEXT"]
    times = [10_000, 0, 10_000, 20_000, 20_000, 0]
    assert batch_roles(kinds, times, "HIL_SENSOR", 0) == [M, M, E, M, A, M]
    assert batch_roles(kinds, times, "HIL_STATE_QUATERNION", 0) == [E, M, M, A, M, M]
    assert batch_roles(["HIL_GPS"], [0], "HIL_SENSOR", 0) == [M]


def test_two_hundred_queued_ticks_are_all_estimated_in_order_with_the_fixes_between_them():
    """A 2 s stall at 100 Hz: every tick but the newest is fed, the GPS fixes stay in their place."""
    kinds, times = [], []
    for k in range(1, 201):
        kinds += ["HIL_SENSOR"] + (["HIL_GPS"] if k % 10 == 0 else [])
        times += [5_000_000 + k * 10_000] + ([0] if k % 10 == 0 else [])
    roles = batch_roles(kinds, times, "HIL_SENSOR", 5_000_000)
    assert roles.count(E) == 199 and roles.count(A) == 1 and roles.count(M) == 20 and D not in roles
    assert roles[-2:] == [A, M]                                      # the newest, then the fix it carries
    assert all(r is M for k, r in zip(kinds, roles) if k == "HIL_GPS")


def test_a_tick_that_cannot_be_fed_in_order_is_dropped():
    """A resent copy (of the newest, or of the sample the clock last ran), a sample from the past,
    one behind the newest in the read: never fed (the clock would refuse them)."""
    tick = "HIL_SENSOR"
    assert batch_roles([tick, tick], [20_000, 20_000], tick, 10_000) == [D, A]          # a resent copy: the last runs
    assert batch_roles([tick, tick], [10_000, 20_000], tick, 10_000) == [D, A]          # the one already run
    assert batch_roles([tick, tick], [5_000, 20_000], tick, 10_000) == [D, A]           # from the past
    assert batch_roles([tick, tick, tick], [30_000, 40_000, 35_000], tick, 20_000) == [E, A, D]
    assert batch_roles([tick, tick, tick, tick], [30_000, 50_000, 40_000, 60_000], tick, 20_000) == [E, E, D, A]


def test_a_sample_from_the_past_behind_a_newer_one_runs_no_iteration():
    """The newest in time runs, whatever the order of the read (a plant that re-sends an old sample)."""
    kinds = ["HIL_SENSOR", "HIL_GPS", "HIL_SENSOR"]
    assert batch_roles(kinds, [30_000, 0, 20_000], "HIL_SENSOR", 10_000) == [A, M, D]
    assert batch_roles(kinds, [20_000, 0, 20_000], "HIL_SENSOR", 10_000) == [D, M, A]      # equals: the last


def test_the_plant_holds_the_command_while_an_answer_is_late_and_stops_once_after_the_timeout():
    ns = 1_000_000
    w = ActuatorWatch(timeout_ns=500 * ns)
    w.sent(0)
    w.sent(10 * ns)                           # a second sample unanswered: the gap runs from the first
    assert not w.stop_due(499 * ns)
    assert w.stop_due(500 * ns) and not w.stop_due(600 * ns) and w.stops == 1
    w.answered(610 * ns)
    assert w.longest_gap_ns == 610 * ns and not w.stopped and w.gap_ns(700 * ns) == 0


def test_a_stall_of_the_plant_itself_is_not_the_firmwares_gap():
    ns = 1_000_000
    w = ActuatorWatch(timeout_ns=100 * ns)
    w.sent(0)
    w.answered(1 * ns)
    w.sent(151 * ns)                          # the plant was stopped 150 ms: nothing was waiting for an answer
    assert not w.stop_due(152 * ns)


def test_the_gcs_budget_is_time_not_a_count_and_reopens_each_iteration_or_period():
    ms = 1_000_000
    b = RxBudget()
    b.open(0)
    assert b.remaining_ns(0, 2 * ms, 10 * ms) == 2 * ms
    assert not b.charge(1 * ms, input_left=False, handled=3) and not b.used_up
    assert b.remaining_ns(3 * ms, 2 * ms, 10 * ms) == 1 * ms          # two calls in one iteration share it
    assert b.charge(1 * ms, input_left=True, handled=3) and b.used_up and b.exhausted == 1
    assert not b.charge(0, input_left=True, handled=0) and b.exhausted == 1       # counted once per iteration
    assert b.reopens_in_ns(4 * ms, 10 * ms) == 6 * ms
    assert b.remaining_ns(10 * ms, 2 * ms, 10 * ms) == 2 * ms and not b.used_up   # no sample for a period
    b.open(12 * ms)
    assert b.remaining_ns(12 * ms, 2 * ms, 10 * ms) == 2 * ms


def test_a_ring_keeps_the_last_values_in_memory_allocated_once():
    r = Ring(4)
    size = r._buf.buffer_info()
    for v in range(10):
        r.append(v)
    assert sorted(r) == [6, 7, 8, 9] and len(r) == 4 and r.total() == 30
    assert r._buf.buffer_info() == size and not Ring(3)


def test_gcs_serving_stops_at_the_budget_and_keeps_the_datagram_read(monkeypatch):
    """A flood: the links are served until the budget is spent (monotonic time given by a fake clock),
    the datagram read when it ran out is handled first next time, both links take turns; from the
    window after one that ran out, past half the budget the flood is shed."""
    from fc_firmware.mavlink import gcs_links
    handled = []
    proto = SimpleNamespace(handle=lambda m, now: handled.append(m) or [], counters=SimpleNamespace(
        bad_frames=0, unsigned_rejected=0, gcs_dropped=0, rejected_commands=0), status_text=lambda *a: None)
    links = gcs_links.GcsLinks(proto, lambda text: None)

    from pymavlink.dialects.v20 import common as M
    frame = M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, 9).pack(M.MAVLink(None, 255, 190))

    reads = []                                          # every datagram read, in order

    class Flood:
        def __init__(self, name):
            self.name, self.n, self.bad_frames, self.unsigned_rejected, self.kernel_dropped = name, 0, 0, 0, 0

        def read_datagram(self):
            self.n += 1
            reads.append((self.name, self.n))
            return frame + f"{self.name}:{self.n}".encode(), ("h", 1)      # a PARAM_SET frame, tagged

        def parse(self, data, addr):
            name, n = data[len(frame):].decode().split(":")
            return [(SimpleNamespace(get_type=lambda: "PARAM_SET", k=(name, int(n))), addr)]

    links.links = [Flood("gcs"), Flood("api")]
    clock = iter(range(0, 10**9, 100_000))             # every clock read 0.1 ms later
    monkeypatch.setattr(gcs_links.time, "monotonic_ns", lambda: next(clock))
    links.budget.open(0)
    links.serve(0, budget_ns=2_000_000, period_ns=10_000_000)
    first = [m.k for m in handled]
    assert 17 <= len(first) <= 20 and {k[0] for k in first} == {"gcs", "api"}    # by time, both links
    assert links.budget.exhausted == 1 and links.budget.used_up
    assert links.shed == 0                              # not yet a flood: nothing dropped
    assert len(reads) == len(first) + 1                 # ... and the one read when the budget ran out is held
    held = {reads[-1]}
    handled.clear()
    links.budget.open(20_000_000)                       # the next window: flooded (the last one ran out)
    links.serve(0, budget_ns=2_000_000, period_ns=10_000_000)
    nxt = [m.k for m in handled]
    (h,) = held
    assert next(k for k in nxt if k[0] == h[0]) == h    # ... handled first (of its link) at the next iteration
    assert 8 <= len(nxt) <= 10 and 8 <= links.shed <= 11  # past half the budget the flood is shed, counted
    assert len(set(first + nxt)) == len(first) + len(nxt)          # nothing handled twice


def test_the_time_base_refuses_one_jump_and_resyncs_on_a_second_that_follows_it():
    from fc_firmware.vehicle.sample_gate import MAX_SAMPLE_JUMP_US, TimeBase, SampleTime
    T = 10_000
    c = TimeBase()
    c.check(0, T)
    far = 2 * MAX_SAMPLE_JUMP_US
    assert c.check(far, T).verdict is SampleTime.IMPLAUSIBLE           # one bad frame: refused
    assert c.check(T, T).verdict is SampleTime.NEW and c.last_us == T   # the real samples go on
    assert c.check(far + T, T).verdict is SampleTime.IMPLAUSIBLE      # after a real gap of 2 s: the first refused ...
    step = c.check(far + 2 * T, T)                                  # ... the next one re-syncs
    assert step.verdict is SampleTime.NEW and step.resynced and c.last_us == far + 2 * T
    assert c.check(far + 3 * T, T) == (SampleTime.NEW, 0, False, False)


def test_log_max_mb_bounds_the_log(tmp_path):
    """--log-max-mb: the per-iteration records stop once the log is that large (checked every 10 s of
    flight), the event saying so is in the log."""
    import os
    from pathlib import Path
    from gcs_tools.engine import InProcessFlight
    from gcs_tools.logread import read_log
    log = tmp_path / "cap.tlog"
    f = InProcessFlight(Path(__file__).parents[1] / "sitl_plant/scenarios/est_hover.toml", str(log), duration_s=40,
                        progress_s=1e9)
    f.fw.args.log_max_mb = 1.0
    f.run()
    size_mb = os.path.getsize(log) / 1e6
    assert 1.0 <= size_mb < 1.0 + 0.7, size_mb           # the limit + at most one check interval (10 s, ~0.65 MB)
    d = read_log(log)
    assert d.t[-1] < 25.0 and any("--log-max-mb" in text for _, text in d.events)


def test_a_flood_is_shed_past_half_the_budget_but_heartbeats_and_setpoints_are_not():
    from pymavlink.dialects.v20 import common as M

    from fc_firmware.mavlink.link import first_message_id
    from fc_firmware.mavlink.rx_budget import SHED_FRACTION, Admission, admit

    budget = 5_000_000
    param_set = M.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, 9).pack(M.MAVLink(None, 255, 190))
    setpoint = M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(M.MAVLink(None, 255, 190))
    assert first_message_id(param_set) == M.MAVLINK_MSG_ID_PARAM_SET
    assert first_message_id(setpoint) == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
    assert first_message_id(b"\x00garbage") is None
    early, late = int(0.4 * budget), int(SHED_FRACTION * budget)
    assert admit(first_message_id(param_set), early, budget, True) is Admission.HANDLE
    assert admit(first_message_id(param_set), late, budget, True) is Admission.SHED
    assert admit(first_message_id(setpoint), late, budget, True) is Admission.HANDLE
    assert admit(M.MAVLINK_MSG_ID_HEARTBEAT, budget - 1, budget, True) is Admission.HANDLE
    assert admit(None, late, budget, True) is Admission.SHED                    # not a frame: nothing urgent
    for msg_id in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_PARAM_SET):
        assert admit(msg_id, budget, budget, True) is Admission.STOP            # spent: the rest waits


def test_without_a_flood_nothing_is_shed_a_slow_command_waits_instead():
    """A few commands whose handling is slow (a busy machine) are never dropped without their ACK:
    shedding starts only after a window ran out with input waiting, and stops once one drains."""
    from pymavlink.dialects.v20 import common as M

    from fc_firmware.mavlink.rx_budget import FLOOD_MIN_DATAGRAMS, SHED_FRACTION, Admission, RxBudget, admit

    budget, period = 5_000_000, 10_000_000
    late = int(SHED_FRACTION * budget) + 1
    b = RxBudget()
    b.remaining_ns(0, budget, period)
    assert not b.flooded
    assert admit(M.MAVLINK_MSG_ID_COMMAND_LONG, late, budget, b.flooded) is Admission.HANDLE
    assert admit(M.MAVLINK_MSG_ID_COMMAND_LONG, budget, budget, b.flooded) is Admission.STOP   # waits, not dropped
    b.charge(budget, input_left=True, handled=FLOOD_MIN_DATAGRAMS)   # this window ran out with input waiting
    b.remaining_ns(period, budget, period)                    # the next window: flooded
    assert b.flooded
    assert admit(M.MAVLINK_MSG_ID_COMMAND_LONG, late, budget, b.flooded) is Admission.SHED
    b.note_shed()
    b.charge(late, input_left=False, handled=FLOOD_MIN_DATAGRAMS)    # drained, but it shed: still a flood
    b.remaining_ns(2 * period, budget, period)
    assert b.flooded
    b.charge(1000, input_left=False, handled=1)                       # a quiet window: the flood is over
    b.remaining_ns(3 * period, budget, period)
    assert not b.flooded
    assert admit(M.MAVLINK_MSG_ID_COMMAND_LONG, late, budget, b.flooded) is Admission.HANDLE


def test_a_window_slowed_by_the_host_is_not_a_flood_and_sheds_nothing_after_it():
    """The window ran out with input waiting after only a few datagrams (the loop descheduled while it
    read, its wall time charged): the next window handles a command past half the budget (it would be
    dropped without its COMMAND_ACK if that counted as a flood); a window that ran out after many
    datagrams is one."""
    from pymavlink.dialects.v20 import common as M

    from fc_firmware.mavlink.rx_budget import FLOOD_MIN_DATAGRAMS, SHED_FRACTION, Admission, RxBudget, admit

    budget, period = 5_000_000, 10_000_000
    late = int(SHED_FRACTION * budget) + 1
    b = RxBudget()
    b.remaining_ns(0, budget, period)
    b.charge(budget, input_left=True, handled=FLOOD_MIN_DATAGRAMS - 1)    # slowed: out of time after a few
    b.remaining_ns(period, budget, period)
    assert not b.flooded
    assert admit(M.MAVLINK_MSG_ID_COMMAND_LONG, late, budget, b.flooded) is Admission.HANDLE
    b.charge(budget, input_left=True, handled=FLOOD_MIN_DATAGRAMS)        # out of time after many: a flood
    b.remaining_ns(2 * period, budget, period)
    assert b.flooded
    assert admit(M.MAVLINK_MSG_ID_COMMAND_LONG, late, budget, b.flooded) is Admission.SHED


def test_a_command_sent_right_after_an_ack_on_a_busy_machine_is_answered(monkeypatch):
    """What a busy host did to a ground station's session: the loop is descheduled while it handles a
    COMMAND_LONG (its ACK already sent), the client's next command arrives meanwhile and is read when
    the budget has run out (held for the next window); the loop is descheduled again before that
    window handles it. That command is handled (once), not shed as a flood's surplus."""
    from fc_firmware.mavlink import gcs_links
    from pymavlink.dialects.v20 import common as M

    handled = []
    proto = SimpleNamespace(handle=lambda m, now: handled.append(m.k) or [], counters=SimpleNamespace(
        bad_frames=0, unsigned_rejected=0, gcs_dropped=0, rejected_commands=0), status_text=lambda *a: None)
    links = gcs_links.GcsLinks(proto, lambda text: None)
    frame = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 4, 0, 0, 0, 0).pack(
        M.MAVLink(None, 255, 190))

    class Session:
        name, bad_frames, unsigned_rejected, kernel_dropped = "gcs", 0, 0, 0

        def __init__(self):
            self.queue = ["first", "second"]

        def read_datagram(self):
            return (frame + self.queue.pop(0).encode(), ("h", 1)) if self.queue else None

        def parse(self, data, addr):
            # the frame is a COMMAND_LONG (what admission reads); what the stand-in protocol is handed, a tag
            return [(SimpleNamespace(get_type=lambda: "PARAM_SET", k=data[len(frame):].decode()), addr)]

    links.links = [Session()]
    now = [0]
    steps = iter([0, 100_000, 6_000_000, 6_100_000,       # window 1: descheduled 6 ms while handling the first
                  20_000_000, 23_000_000, 23_100_000])     # window 2: 3 ms before the held one is admitted
    monkeypatch.setattr(gcs_links.time, "monotonic_ns", lambda: now.__setitem__(0, next(steps, now[0])) or now[0])
    links.budget.open(0)
    links.serve(0, budget_ns=5_000_000, period_ns=10_000_000)
    assert handled == ["first"] and links.budget.used_up          # the second read when the budget ran out: held
    links.budget.open(20_000_000)
    links.serve(0, budget_ns=5_000_000, period_ns=10_000_000)
    assert handled == ["first", "second"] and links.shed == 0


def test_the_samples_between_two_times_are_their_whole_periods_less_one():
    """One rule for the sample clock's missed count and the loop's restart of MIAC's regression: a spacing of
    one period, a little off it (jitter) or below it skips nothing; 2, 3 periods skip 1, 2; a spacing that is
    not a whole number of periods counts only its whole ones (a plant at 1.5 T skips nothing)."""
    from fc_firmware.vehicle.inner_loop import samples_between
    from fc_firmware.vehicle.sample_gate import TimeBase
    T = 10_000
    cases = {T: 0, T - 1: 0, T + 1: 0, 14_999: 0, 15_000: 0, 19_999: 0, 2 * T: 1, 25_000: 1, 3 * T: 2, 0: 0, -T: 0}
    assert {gap: samples_between(gap, T) for gap in cases} == cases
    for gap, n in cases.items():
        if gap > 0:
            clock = TimeBase()
            clock.check(1_000_000, T)
            assert clock.check(1_000_000 + gap, T).missed == n, gap


def _loop_flying_square_waves():
    """An InnerLoop armed in the air on MIAC, fed a vehicle that answers its roll input as the discrete double
    integrator it is designed for (J = ATT_J_X), pitch and yaw at rest."""
    from fc_firmware.parameters.param_table import make_param_table
    from fc_firmware.vehicle.inner_loop import InnerLoop, Sample
    from simlink.rotation import euler_to_quat
    p = make_param_table()
    p.update({"VEH_ARM_START": 1, "ATT_MODE": 1, "REF_MODE": 2})
    loop = InnerLoop(p)
    T, L, J = p["VEH_PERIOD_US"] * 1e-6, p["VEH_ARM_L"], p["ATT_J_X"]
    state = {"phi": 0.0, "rate": 0.0}

    def step(t_us: int, run: bool = True) -> None:
        if run:
            out = loop.step(Sample(t_us, euler_to_quat(state["phi"], 0.0, 0.0), (state["rate"], 0.0, 0.0), 0.0))
            state["u"] = out.control.u2_n
        u = state.get("u", 0.0)                  # skipped: the rotors keep the last command
        state["phi"] += T * state["rate"] + T * T * L / (2 * J) * u
        state["rate"] += T * L / J * u

    return loop, step, round(T * 1e6)


def test_the_loop_restarts_miacs_regression_after_a_gap_and_only_then():
    loop, step, T_US = _loop_flying_square_waves()
    for k in range(300):
        step(k * T_US)
    est = loop.roll.estimator
    assert est.restarts == 0 and est.rls.updates > 200            # no gap, no restart: every sample one period on
    updates = est.rls.updates
    step(300 * T_US, run=False)                                  # one sample the loop never ran on
    for k in range(301, 304):
        step(k * T_US)
    assert est.restarts == 1 and loop.pitch.estimator.restarts == 1
    assert est.rls.updates == updates + 1                        # 301, 302 restart the history; 303 updates


def test_a_disarm_in_between_restarts_the_regression_at_the_rearm():
    """Disarmed, the estimators do not run; armed again, their first update is two samples later (its history
    starts afresh), not one spanning the pause."""
    loop, step, T_US = _loop_flying_square_waves()
    for k in range(100):
        step(k * T_US)
    est = loop.roll.estimator
    loop.disarm()
    for k in range(100, 150):
        step(k * T_US)
    loop.arm()
    updates = est.rls.updates
    step(150 * T_US)
    step(151 * T_US)
    assert est.rls.updates == updates and est.restarts == 1
    step(152 * T_US)
    assert est.rls.updates == updates + 1
