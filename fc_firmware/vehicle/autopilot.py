"""The autopilot: PX4's roles around the paper's attitude loop, one step per iteration (pure).

    commander ── mode, failsafes, arming ──┐
    navigator (auto modes) ─┐               │
    sticks / offboard ──────┴─> trajectory ─┴─> position control ─> tilt refs + thrust ─┐
                                     (attitude modes: tilt refs + climb rate) ──────────┴─> InnerLoop
    land detector <── thrust, speeds                      battery <── rotor speeds ─────┘

Whatever the mode, :class:`~fc_firmware.vehicle.inner_loop.InnerLoop` (fixed, MIAC or
MRAC tilt control, the mixer) is the inner loop, and its inertia estimates stay live. STABILIZED
and attitude OFFBOARD setpoints keep the paper's height loop, so the paper's figure scenarios fly
exactly as before; position modes command the thrust from the vertical velocity loop instead.
No I/O, no clocks: time is the sample's.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

from fc_firmware.commander.battery import BatteryDrain, BatterySim, BatteryState
from fc_firmware.commander.commander import (FAILSAFES, INFO, WARNING, MODE_ALTCTL, MODE_HOLD, MODE_LAND, MODE_MISSION, MODE_OFFBOARD,
                                   MODE_POSCTL, MODE_RTL, MODE_STABILIZED, MODE_TAKEOFF, Commander, Situation,
                                   Verdict)
from fc_firmware.commander.modes import MODE_DESCEND, MODE_FOLLOW, MODE_ORBIT
from fc_firmware.commander.motor_test import MotorTest
from fc_firmware.commander.transitions import Request, Source
from fc_firmware.commander import failure_injection
from fc_firmware.commander import transitions
from fc_firmware.control.height import HeightLock
from fc_firmware.control.position import AttitudeSetpoint, Limits, PositionController, Setpoint, State
from fc_firmware.vehicle.inner_loop import InnerLoop, Sample, StepOutput
from fc_firmware.navigator.geofence import GeofenceMonitor
from fc_firmware.land_detector.land_detector import LandDetector, LandInput
from fc_firmware.setpoints.descend import Descend
from fc_firmware.setpoints.manual_tasks import altitude_task, braking_task, position_task
from fc_firmware.setpoints import orbit as orbit_task
from fc_firmware.setpoints.follow import FollowTarget, TargetFix
from fc_firmware.setpoints.orbit import Orbit, OrbitPlan
from fc_firmware.navigator.mission import items as mission_items
from fc_firmware.navigator.mission.executor import Context as MissionContext, MissionExecutor, item_position, land_start
from fc_firmware.navigator.mission.plan import ScenarioPlan
from fc_firmware.navigator.mission.storage import MissionStore
from fc_firmware.navigator import home as home_mod
from fc_firmware.navigator.home import NO_HOME, Home
from fc_firmware.navigator.navigator import DEFAULT_SPEEDS, Navigator, NavOutput, Task
from fc_firmware.parameters.params import ParamTable
from fc_firmware.logger.records import NavRecord, nav_record
from fc_firmware.setpoints.types import TiltSetpoint
from fc_firmware.vehicle.state_input import StateInput
from simlink.geo import GeoPoint, to_local
from simlink.rotation import quat_to_euler
from simlink.gravity import GRAVITY_M_S2

NAN = math.nan
NAN3 = (NAN, NAN, NAN)
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4     # MAV_LANDED_STATE
STICK_TAKEOFF_M_S = 0.3       # a climb command above this takes off from the ground in a stick mode
BATTERY_EVERY = 10            # iterations per battery update
CLIMB_THRUST = 1.05           # thrust / hover thrust above which the land detector sees a climb
TOUCHDOWN_THRUST = 0.2        # thrust / hover thrust once a descent has ground contact (below LNDMC_LOW_T_THR)
SCRIPTED_FIX_US = 1_000_000   # a scenario's moving target: one FOLLOW_TARGET fix a second (as MAVSDK)
DESCENT_M_S = 0.1             # a velocity setpoint descending faster than this commands a descent (as _climbs)


class Autopilot:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.fc = InnerLoop(params)
        self.commander = Commander(params)
        self.navigator = Navigator(params)
        self.position = PositionController(params)
        self.height_lock = HeightLock()
        self.land = LandDetector(params)
        self.battery = BatterySim(params)
        self.drain = BatteryDrain(self.battery, params, BATTERY_EVERY)
        self.missions = MissionStore()                     # mission, fence and rally plans (the GCS uploads them)
        self.mission = MissionExecutor(params, self.navigator, self.missions)
        self.fence = GeofenceMonitor(params, self.missions)
        self.motor_test = MotorTest(params)     # MAV_CMD_DO_MOTOR_TEST, disarmed
        self.battery_state: BatteryState = self.battery.state
        self.state_input = StateInput(params)    # the state flown on: the plant's truth or the onboard estimate
        self.home: Home | None = None
        self.manual_home = False                 # set by MAV_CMD_DO_SET_HOME: arming keeps it (PX4)
        self.origin: GeoPoint | None = None      # the local NED origin (set by the shell from the first sample)
        self.plant_ok = False
        self.state = State((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        self.last: StepOutput | None = None
        self._started = False
        self._epoch_seen = -1                    # the commander's transitions started here (Commander.epoch)
        self._hold: tuple[float, float, float] = (NAN, NAN, NAN)    # stick modes: position held at centre
        self._pos_out: AttitudeSetpoint | None = None
        self._traj: Setpoint | None = None
        self._scripted: Setpoint | None = None   # an onboard offboard setpoint (scenario schedule)
        self._nav: NavOutput | None = None
        self._plan: ScenarioPlan | None = None   # a scenario's mission, stored at the first sample
        self._plans_seen = -1                    # MissionStore.changes when the plans were last taken
        self._orbit: Orbit | None = None         # ORBIT: the circle flown
        self._follow: FollowTarget | None = None  # AUTO.FOLLOW_TARGET: the target followed
        self._descend = Descend()                # DESCEND: the landing without a height
        self._target_fix: TargetFix | None = None  # the newest FOLLOW_TARGET fix
        self._scripted_target: TargetFix | None = None  # a scenario's moving target (its start and velocity)
        #: accepted failure injections, forwarded to the plant before the next answer (never read here)
        self.injections: list[failure_injection.Injection] = []

    # -- requests (ground station, schedule) ---------------------------------------------------
    def situation(self) -> Situation:
        h = self.state_input.health      # None: the truth (always valid)
        return Situation(self.fc.armed, self.land.landed, self.plant_ok, self.battery_state.warning,
                         h is None or h.attitude, h is None or h.xy, h is None or h.z, self.mission.valid,
                         self.inside_fence(self.state.position_m), self._still())

    def _still(self) -> bool:
        v = self.state.velocity_m_s
        return self.land.still(v[2], math.hypot(v[0], v[1]))

    def inside_fence(self, position_m: tuple[float, float, float]) -> bool:
        """Is ``position_m`` (NED) inside the geofence as enforced (every zone and distance limit,
        GF_ACTION not 0)? Arming there, or a goto to it, is allowed."""
        fence = self.fence
        if not fence.active:
            return True
        home = self.home or NO_HOME
        return fence.arming_check(position_m, (home.north_m, home.east_m, home.down_m)).accepted

    def arm(self) -> Verdict:
        verdict = self.commander.may_arm(self.situation())
        if verdict.accepted and not self.fc.armed:
            self.motor_test.stop()
            self.fc.arm()
            self.position.reset()
            self._set_home()
        return verdict

    def inject_failure(self, unit: float, failure_type: float, instance: float) -> failure_injection.Decision:
        """MAV_CMD_INJECT_FAILURE (:mod:`fc_firmware.commander.failure_injection`): an accepted one is
        queued for the plant, or, the battery, given to the battery simulator."""
        decision = failure_injection.decide(bool(self.params.integer("SYS_FAILURE_EN")), unit, failure_type, instance)
        if decision.injection is not None:
            self.injections.append(decision.injection)
        if decision.battery_empty is not None:
            self.battery.force_empty = decision.battery_empty
            self.commander.notify(WARNING if decision.battery_empty else INFO, decision.text)
        return decision

    def disarm(self, force: bool = False) -> Verdict:
        verdict = self.commander.may_disarm(self.situation(), force)
        if verdict.accepted:
            self.fc.disarm()
        return verdict

    def set_mode(self, mode: int, now_us: int) -> Verdict:
        if mode == MODE_ORBIT:                 # the mode alone: PX4's default orbit about where it is
            return self.orbit(now_us, self._default_orbit())
        return self.commander.request_mode(mode, now_us, self.situation())

    def orbit(self, now_us: int, o: OrbitPlan) -> Verdict:
        """Fly the orbit ``o`` (MAV_CMD_DO_ORBIT): only in the air, and only a circle inside the
        geofence (every point of it, as PX4's GF_PREDICT for a goto)."""
        inside = all(self.inside_fence(pt) for pt in orbit_task.circle_points(o))
        verdict = self.commander.request_mode(MODE_ORBIT, now_us, self.situation(), goto=True,
                                              target_inside_fence=inside)
        if verdict.accepted:
            self._epoch_seen = self.commander.epoch
            self.mission.activate(False)
            self.navigator.stop()
            self._orbit, self._follow = Orbit(o, self.state), None
        return verdict

    def _default_orbit(self) -> OrbitPlan:
        """The orbit of the mode alone (no command): the current one, else PX4's default about here."""
        o = orbit_task.plan(self.params, self.state, NAN, NAN, NAN, None, NAN, self.orbit_plan())
        assert isinstance(o, OrbitPlan), o      # the defaults are within the limits
        return o

    def orbit_plan(self) -> OrbitPlan | None:
        """The orbit flown (ORBIT_EXECUTION_STATUS), or None in another mode."""
        return self._orbit.plan if self._orbit is not None and self.commander.nav_mode == MODE_ORBIT else None

    def follow_target(self, fix: TargetFix) -> None:
        """A FOLLOW_TARGET fix: the target's estimate (followed in AUTO.FOLLOW_TARGET)."""
        self._target_fix = fix
        if self._follow is not None:
            self._follow.fix(fix)

    def takeoff(self, now_us: int, altitude_m: float | None = None) -> Verdict:
        verdict = self.set_mode(MODE_TAKEOFF, now_us)
        if verdict.accepted:
            self._epoch_seen = self.commander.epoch
            self._hold = self.state.position_m
            self.mission.activate(False)
            self._takeoff_task(altitude_m)
        return verdict

    def goto(self, now_us: int, target_m: tuple[float, float, float], yaw_rad: float = NAN) -> Verdict:
        """Fly to ``target_m`` (NED) and hold there (MAV_CMD_DO_REPOSITION); only in the air."""
        verdict = self.commander.request_mode(MODE_HOLD, now_us, self.situation(), goto=True,
                                              target_inside_fence=self.inside_fence(target_m))
        if verdict.accepted:
            self._epoch_seen = self.commander.epoch
            self._hold = self.state.position_m
            self.mission.activate(False)
            self.navigator.loiter(self.state, target_m, yaw_rad)
        return verdict

    def land_start(self, now_us: int) -> tuple[Verdict, str]:
        """MAV_CMD_DO_LAND_START (MAVProxy's ``land``): in the air, fly the stored mission's landing
        sequence (from its DO_LAND_START item, PX4's navigator); without one, AUTO.LAND here. The
        verdict, and what was flown."""
        m = self.mission
        m.sync(self.fc.armed)
        start = land_start(m.items) if m.valid else None
        if start is None or not self.fc.armed or self.land.landed:
            verdict = self.set_mode(MODE_LAND, now_us)
            return verdict, "no landing sequence in the mission: landing here" if start is None else ""
        return self.start_mission(now_us, start), f"landing sequence from mission item {start}"

    def set_home(self, home_m: tuple[float, float, float] | None, yaw_rad: float = NAN) -> None:
        """MAV_CMD_DO_SET_HOME: home at ``home_m`` (NED; kept through arming, as PX4's manual home)
        with heading ``yaw_rad`` (NaN: the heading kept), or (None) where the vehicle is now."""
        if home_m is None:
            self.manual_home = False
            self._set_home()
            return
        yaw = yaw_rad if math.isfinite(yaw_rad) else (self.home.yaw_rad if self.home else self.state.yaw_rad)
        self.home = Home(home_m[0], home_m[1], home_m[2], yaw)
        self.manual_home = True

    def load_plan(self, plan: ScenarioPlan) -> None:
        """A scenario's mission, fence and rally points: stored at the first sample, when the origin
        is known (items in local metres are placed about it)."""
        self._plan = plan

    def start_mission(self, now_us: int, first: int | None = None) -> Verdict:
        """MAV_CMD_MISSION_START: fly AUTO.MISSION from item ``first`` (None: the current one),
        arming first on the ground (PX4)."""
        m = self.mission
        if not m.valid:
            return Verdict(False, f"mission start: {m.unflyable}")
        m.sync(self.fc.armed)                     # a mission stored since the last iteration
        if first is not None and not m.set_current(first):
            return Verdict(False, f"mission start: no item {first} (the mission has {len(m.items)})")
        if not self.fc.armed:
            # the mode first, as PX4: a mission the gate refuses does not leave the vehicle armed
            c = self.commander
            mode = transitions.decide(Request(MODE_MISSION, Source.OPERATOR),
                                      c.gate_state(self.situation(), now_us)._replace(armed=True))
            if not mode.accepted:
                return Verdict(False, mode.reason)
            verdict = self.arm()
            if not verdict.accepted:
                return verdict
        return self.set_mode(MODE_MISSION, now_us)

    def fly_scripted(self, now_us: int, sp: Setpoint) -> Verdict:
        """From now on feed ``sp`` as the offboard setpoint every iteration and fly OFFBOARD."""
        self._scripted = sp
        self.commander.offboard.accept(sp, now_us, "schedule")
        return self.set_mode(MODE_OFFBOARD, now_us)

    def script_target(self, now_us: int, start_m: tuple[float, float, float],
                      velocity_m_s: tuple[float, float, float]) -> None:
        """From now on feed a target moving from ``start_m`` at ``velocity_m_s`` (NED), a fix every
        SCRIPTED_FIX_US, as a ground station's follow-me would (a scenario's schedule)."""
        self._scripted_target = TargetFix(now_us, start_m, velocity_m_s)
        self._feed_scripted_target(now_us)

    def _feed_scripted_target(self, now_us: int) -> None:
        t = self._scripted_target
        last = self._target_fix
        if t is None or (last is not None and now_us - last.time_us < SCRIPTED_FIX_US):
            return
        dt = (now_us - t.time_us) * 1e-6
        self.follow_target(TargetFix(now_us, tuple(p + v * dt for p, v in zip(t.position_m, t.velocity_m_s)),  # type: ignore[arg-type]
                                     t.velocity_m_s))

    # -- one iteration -------------------------------------------------------------------------
    def step(self, s: Sample) -> StepOutput:
        p = self.params.values
        dt = p["VEH_PERIOD_US"] * 1e-6
        if not self._started:
            self._started = True
            self._set_home(s)             # home: the first position (PX4), set again at arming
            if self._plan is not None and self.origin is not None:
                for mission_type, items in self._plan.place(self.origin).items():
                    if items:
                        self.missions.replace(mission_type, items)
            if p["VEH_ARM_START"]:        # the scenario starts armed in the air (the paper's figures)
                self.fc.arm()
                self.land.reset(landed=False)
        phi, theta, psi = quat_to_euler(*s.q)
        self.state = State((s.north_east_m[0], s.north_east_m[1], s.z_m), s.velocity_ned_m_s, psi)
        if not self.fc.armed:
            self._set_home()              # disarmed, home follows the settling estimate until arming (PX4)
        c = self.commander
        if self._scripted is not None and c.nav_mode == MODE_OFFBOARD:
            c.offboard.accept(self._scripted, s.time_us, "schedule")
        self._feed_scripted_target(s.time_us)
        c.update(s.time_us, self.situation())
        self._plans_and_fence()
        if c.take_disarm():
            self.fc.disarm()
        if c.epoch != self._epoch_seen:
            self._enter(c.nav_mode)
        setpoint, idle = self._setpoint(s, dt)
        if self.land.ground_contact and self._pos_out is not None and not idle:
            # touched down (ground contact needs low thrust and a commanded descent: never in the air):
            # thrust to the land detector's "maybe landed" level, as PX4's position controller at
            # ground contact, so maybe landed and landed follow within two stages
            setpoint = replace(setpoint, thrust_n=TOUCHDOWN_THRUST * p["VEH_MASS"] * GRAVITY_M_S2)
        if setpoint.thrust_n is not None and not idle:
            self._track_height(s.z_m)
        # the inertia estimate holds through a landing's descent: the ground holds the vehicle from the
        # touchdown until ground contact is confirmed, and those samples are no free response
        landing = (self._nav is not None and self._nav.descending) or self.commander.nav_mode == MODE_DESCEND
        test = None if self.fc.armed else self.motor_test.output(s.time_us)
        out = self.fc.step(s, setpoint, idle=idle, estimate=not (self.land.ground_contact or landing), motor_test=test)
        self._update_land_detector(s, out)
        self._drain(out, dt)
        self.last = out._replace(nav=self._record())
        return self.last

    def _enter(self, mode: int) -> None:
        """Start what ``mode`` needs (the navigator's task, the stick modes' hold point): every
        transition starts its mode afresh, so a failsafe's HOLD ends a goto and a scripted stream."""
        self._epoch_seen = self.commander.epoch
        if self.commander.last_source is Source.FAILSAFE:
            self._scripted = None
        s, nav = self.state, self.navigator
        self._hold = s.position_m
        self.mission.activate(mode == MODE_MISSION)
        if mode == MODE_TAKEOFF:
            self._takeoff_task()
        elif mode == MODE_HOLD:       # where braking stops; a fence's HOLD at the crossing (PX4: short of the fence)
            nav.loiter(s, s.position_m if self.commander.failsafe == "geofence" else None)
        elif mode == MODE_LAND:
            nav.land(s)
        elif mode == MODE_RTL:
            nav.rtl(s, self._rtl_destination())
        elif mode == MODE_MISSION:
            pass                          # the executor starts the current item at the next update
        else:
            nav.stop()
        if mode != MODE_ORBIT:
            self._orbit = None
        elif self._orbit is None:         # entered by another path than orbit(): the default orbit
            self._orbit = Orbit(self._default_orbit(), s)
        self._follow = FollowTarget(self.params, s, self._home_down()) if mode == MODE_FOLLOW else None
        self._descend.reset()
        if self._follow is not None and self._target_fix is not None:
            self._follow.fix(self._target_fix)

    def _takeoff_task(self, altitude_m: float | None = None) -> None:
        """AUTO.TAKEOFF's task, at the default cruise speeds (PX4's take-off resets the cruising speed)."""
        self.navigator.speeds = DEFAULT_SPEEDS
        self.navigator.takeoff(self.state, self._home_down(), altitude_m)

    def _setpoint(self, s: Sample, dt: float) -> tuple[TiltSetpoint, bool]:
        """The inner loop's setpoint for this iteration, and whether the rotors only idle."""
        c, mode = self.commander, self.commander.nav_mode
        landed = self.fc.armed and self.land.landed
        self._pos_out, self._nav = None, None
        sticks = c.sticks.setpoint if isinstance(c.sticks.setpoint, TiltSetpoint) else TiltSetpoint()
        if mode == MODE_STABILIZED:
            return self._paper_height(sticks, landed, dt), landed and not self._lifts(sticks)
        if mode == MODE_OFFBOARD:
            sp = c.offboard.setpoint
            if isinstance(sp, TiltSetpoint):
                return self._paper_height(sp, landed, dt), landed and not self._lifts(sp)
            return self._fly(sp, None, dt), landed and not _climbs(sp, self.state)
        if mode in (MODE_ALTCTL, MODE_POSCTL):
            if landed and not sticks.climb_m_s > STICK_TAKEOFF_M_S:
                self._hold = self.state.position_m
                return TiltSetpoint(), True
            task = altitude_task if mode == MODE_ALTCTL else position_task
            traj, self._hold, tilt = task(self.params, self.state, sticks, self._hold)
            return self._fly(traj, None, dt, tilt), False
        if mode == MODE_DESCEND:
            return self._fly_descend(s.time_us, sticks, landed, dt)
        p = self.params.values
        cruise = Limits(p["MPC_XY_CRUISE"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"])
        if mode == MODE_ORBIT and self._orbit is not None:        # _enter starts both tasks
            return self._fly(*self._orbit.update(self.state, cruise), dt), False
        if mode == MODE_FOLLOW and self._follow is not None:
            return self._fly(*self._follow.update(self.state, s.time_us, cruise), dt), False
        if mode == MODE_MISSION:
            nav = self._fly_mission(s.time_us)
        else:
            nav = self.navigator.update(self.state, self.land.landed, self._home_down())
        self._nav = nav
        if nav.task is Task.TAKEOFF and nav.done:
            c.takeoff_done(self.situation())
            self._epoch_seen = c.epoch
            self.navigator.hold_target(self.state)
        if landed and (nav.task in (Task.LAND, Task.RTL_LAND, Task.IDLE) or mode == MODE_HOLD):
            return TiltSetpoint(), True
        return self._fly(nav.setpoint, nav.limits, dt), False

    def _fly_descend(self, now_us: int, sticks: TiltSetpoint, landed: bool, dt: float) -> tuple[TiltSetpoint, bool]:
        """DESCEND (:mod:`fc_firmware.setpoints.descend`): on the vertical velocity loop while a
        vertical velocity is known, else a thrust below hover; idle once landed."""
        if landed:
            return TiltSetpoint(), True
        h = self.state_input.health
        p = self.params.values
        cmd = self._descend.update(now_us, dt, p["MPC_LAND_SPEED"], h is None or h.z, self.state_input.accel_down_m_s2,
                                   sticks, p["VEH_MASS"] * GRAVITY_M_S2, TOUCHDOWN_THRUST)
        if cmd.velocity is not None:
            return self._fly(cmd.velocity, None, dt, cmd.tilt), False
        assert cmd.attitude is not None
        return cmd.attitude, False

    def _fly_mission(self, now_us: int) -> NavOutput:
        """AUTO.MISSION: the executor's navigator output; its texts reported, its hand-over applied."""
        m = self.mission
        nav = m.update(MissionContext(self.state, self.land.landed, self.fc.armed, now_us, self._home_down(),
                                      self._locate))
        for text in m.take_texts():
            self.commander.notify(INFO, text)
        handover = m.take_mode_request()
        if handover is not None:
            self.commander.navigator_mode({"rtl": MODE_RTL, "hold": MODE_HOLD}.get(handover, MODE_LAND),
                                          self.situation())
        return nav

    def _locate(self, item: mission_items.MissionItem) -> tuple[float, float, float]:
        origin = self.origin
        assert origin is not None, "a mission flies only after the first sample (the origin)"
        return item_position(item, lambda lat, lon, alt: to_local(origin, GeoPoint(lat, lon, alt)),
                             origin.alt_m - self._home_down(), self.state.position_m)

    def _to_ne(self) -> Callable[[float, float], tuple[float, float]] | None:
        return home_mod.north_east(self.origin)

    def _plans_and_fence(self) -> None:
        """Newly stored plans taken; the geofence checked on this sample (a breach's action starts
        in this iteration). Cheap when nothing is stored and no GF_MAX_* is set."""
        m, fence = self.mission, self.fence
        if self.missions.changes != self._plans_seen or (m.finished and not self.fc.armed) or m.has_texts:
            self._plans_seen = self.missions.changes
            m.sync(self.fc.armed)
            for text in m.take_texts():
                self.commander.notify(INFO, text)
            if fence.stale():
                for text in fence.load(self._to_ne()):
                    self.commander.notify(WARNING, text)
                if fence.stale():              # no origin yet: look again next time
                    self._plans_seen = -1
        p = self.params.values
        if not (fence.zones or p["GF_MAX_HOR_DIST"] > 0.0 or p["GF_MAX_VER_DIST"] > 0.0):
            return
        home = self.home or NO_HOME
        breach = fence.update(self.state.position_m, (home.north_m, home.east_m, home.down_m),
                              self.fc.armed and not self.land.landed)
        if breach is not None:
            self.commander.failsafe_action("geofence", breach.mode, breach.text, self.situation(),
                                           terminate=breach.action == 4)

    def _rtl_destination(self) -> tuple[float, float, float]:
        to_ne = self._to_ne()
        rally = [to_ne(p.lat_deg, p.lon_deg) for p in self.missions.items(mission_items.RALLY)] if to_ne else []
        return home_mod.rtl_destination(self.home or NO_HOME, self.state.position_m, rally)

    def _lifts(self, sp: TiltSetpoint) -> bool:
        """Does this attitude-level setpoint ask to leave the ground (a climb, or thrust above hover)?"""
        if sp.thrust_n is not None:
            return sp.thrust_n > CLIMB_THRUST * self.params["VEH_MASS"] * GRAVITY_M_S2
        return sp.climb_m_s > STICK_TAKEOFF_M_S

    def _fly(self, sp: Setpoint, limits: Limits | None, dt: float,
             tilt: tuple[float, float] | None = None) -> TiltSetpoint:
        if self.land.landed:               # leaving the ground: start the integrators from zero
            self.position.reset()
        h = self.state_input.health
        if h is not None and not h.xy:     # no horizontal estimate: horizontal position and speed uncontrolled,
            # level (PX4's FlightTaskDescend: zero horizontal acceleration; no velocity loop on a dead-reckoned
            # velocity, no integrator trim learnt against a tilt the estimate no longer sees)
            sp = sp._replace(position_m=(NAN, NAN, sp.position_m[2]), velocity_m_s=(NAN, NAN, sp.velocity_m_s[2]),
                             acceleration_m_s2=(0.0, 0.0, sp.acceleration_m_s2[2]))
        out = self.position.update(self.state, sp, dt, limits, tilt)
        self._pos_out = out
        self._traj = sp
        return TiltSetpoint(out.roll_rad, out.pitch_rad, out.yaw_rate_rad_s, 0.0, out.thrust_n)

    def _paper_height(self, sp: TiltSetpoint, landed: bool, dt: float) -> TiltSetpoint:
        """``sp`` for the paper's height loop once the height is locked; until then (just after the
        position loops flew) the vertical velocity loop brakes to ``sp``'s climb rate."""
        if sp.thrust_n is not None:
            return sp                      # the thrust is given: no height loop
        h = self.state_input.health
        can_brake = not landed and (h is None or h.z)
        if self.height_lock.update(self.position.vertical.v, self.state.velocity_m_s[2], sp.climb_m_s, can_brake):
            self.position.release()
            return sp
        traj, tilt = braking_task(sp)
        return self._fly(traj, None, dt, tilt)

    def _track_height(self, z_m: float) -> None:
        """While the position loops command the thrust, keep the paper's height loop (STABILIZED,
        attitude OFFBOARD) at the height flown, so switching to it holds that height instead of
        flying back to HGT_SP_M (a mode switch in the air)."""
        fc = self.fc
        self.height_lock.release()
        fc.height_offset_m = -z_m - self.params["HGT_SP_M"]
        fc.height.start_at(z_m)

    def _update_land_detector(self, s: Sample, out: StepOutput) -> None:
        """A climb is commanded while a task climbs (take-off, RTL's climb), the trajectory setpoint
        the position loops fly asks to leave the ground (``_climbs``: an offboard position or velocity
        target above, PX4's FlightTask::_checkTakeoff; the touchdown thrust at ground contact would
        otherwise keep the thrust from ever showing it) or the thrust exceeds CLIMB_THRUST x hover
        (a take-off from the ground in any mode: idling gives u1 = 0). A descent
        is commanded while a task lands or the position controller's velocity setpoint descends
        faster than DESCENT_M_S (PX4: the trajectory's vertical velocity). Without a height estimate
        the vertical speed is not known (the detector then judges thrust and rotation)."""
        hover_n = self.params["VEH_MASS"] * GRAVITY_M_S2
        v, nav, u1, pos = self.state.velocity_m_s, self._nav, out.control.u1_n, self._pos_out
        climbing = bool(nav and nav.climbing) or u1 > CLIMB_THRUST * hover_n \
            or (pos is not None and self._traj is not None and _climbs(self._traj, self.state))
        descending = bool(nav and nav.descending) or (pos is not None and pos.velocity_sp_m_s[2] > DESCENT_M_S)
        h = self.state_input.health
        self.land.update(s.time_us, LandInput(self.fc.armed, v[2], math.hypot(v[0], v[1]),
                                              u1 / hover_n if self.fc.armed else 0.0,
                                              descending, climbing, climb_rate_control=pos is not None,
                                              vertical_speed_valid=h is None or h.z,
                                              tilt_rate_rad_s=math.hypot(s.rate_rad_s[0], s.rate_rad_s[1])))
        self.state_input.set_in_air(self.fc.armed and not self.land.landed)

    def _drain(self, out: StepOutput, dt: float) -> None:
        c = out.control
        state = self.drain.add(c.omega1_rad_s, c.omega2_rad_s, c.omega3_rad_s, c.omega4_rad_s, dt)
        if state is not None:
            self.battery_state = state

    # -- bookkeeping ---------------------------------------------------------------------------
    def _set_home(self, s: Sample | None = None) -> None:
        if self.manual_home and self.home is not None:
            return                        # set by the operator: kept (PX4's manual home)
        pos = self.state.position_m if s is None else (s.north_east_m[0], s.north_east_m[1], s.z_m)
        yaw = self.state.yaw_rad if s is None else quat_to_euler(*s.q)[2]
        self.home = Home(pos[0], pos[1], pos[2], yaw)

    def _home_down(self) -> float:
        return self.home.down_m if self.home else self.state.position_m[2]

    def home_amsl_m(self) -> float | None:
        """Home's altitude above mean sea level (the origin's before arming), or None."""
        return home_mod.home_amsl_m(self.origin, self.home)

    def home_global(self) -> GeoPoint | None:
        return home_mod.home_global(self.origin, self.home)

    def global_to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float] | None:
        """NED of a geographic point; a NaN coordinate keeps the vehicle's current one. None without an origin."""
        return home_mod.global_to_local(self.origin, self.state.position_m, lat_deg, lon_deg, alt_amsl_m)

    def landed_state(self) -> int:
        if not self.fc.armed or self.land.landed:
            return LANDED_ON_GROUND
        nav = self._nav
        if nav is not None and nav.task is Task.TAKEOFF:
            return LANDED_TAKEOFF
        if (nav is not None and nav.descending) or self.commander.nav_mode == MODE_DESCEND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    def _record(self) -> NavRecord:
        s, b, home, out = self.state, self.battery_state, self.home, self._pos_out
        traj = self._traj if out is not None else None
        return nav_record(s.position_m, s.velocity_m_s, traj.position_m if traj is not None else NAN3,
                          out.velocity_sp_m_s if out is not None else NAN3, traj.yaw_rad if traj is not None else NAN,
                          self.commander.nav_mode, self.landed_state(), FAILSAFES[self.commander.failsafe],
                          b.voltage_v, b.current_a, b.used_mah, b.remaining, home.ned_m if home else NAN3)


def _climbs(sp: Setpoint, s: State) -> bool:
    """Does this trajectory setpoint ask to leave the ground (upwards position or velocity)?"""
    z, vz = sp.position_m[2], sp.velocity_m_s[2]
    return (math.isfinite(z) and z < s.position_m[2] - 0.1) or (math.isfinite(vz) and vz < -0.1)
