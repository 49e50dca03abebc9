"""Flight modes: PX4's main modes and AUTO sub modes, keyed ``main | sub << 8``, and their
HEARTBEAT / SET_MODE encoding (``custom_mode``: main mode in bits 16-23, sub mode in bits 24-31)."""
from __future__ import annotations

MODE_ALTCTL, MODE_POSCTL, MODE_AUTO, MODE_OFFBOARD, MODE_STABILIZED = 2, 3, 4, 6, 7     # PX4 main modes
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6                   # PX4 AUTO sub modes
SUB_FOLLOW_TARGET = 8                                                                     # PX4 AUTO sub mode
SUB_ORBIT = 1               # PX4's POSCTL sub mode: NAVIGATION_STATE_ORBIT is reported as POSCTL / ORBIT
MODE_TAKEOFF = MODE_AUTO | SUB_TAKEOFF << 8
MODE_HOLD = MODE_AUTO | SUB_LOITER << 8
MODE_RTL = MODE_AUTO | SUB_RTL << 8
MODE_LAND = MODE_AUTO | SUB_LAND << 8
MODE_MISSION = MODE_AUTO | SUB_MISSION << 8
MODE_FOLLOW = MODE_AUTO | SUB_FOLLOW_TARGET << 8
MODE_ORBIT = MODE_POSCTL | SUB_ORBIT << 8
#: PX4's NAVIGATION_STATE_DESCEND: the landing without a height estimate, entered only by a failsafe and
#: reported as AUTO.LAND (PX4's custom mode for it); a flag above the (main, sub) byte pair keeps it apart
MODE_DESCEND = MODE_LAND | 1 << 16
MODE_NAMES_PX4 = {MODE_STABILIZED: "STABILIZED", MODE_ALTCTL: "ALTCTL", MODE_POSCTL: "POSCTL",
                  MODE_OFFBOARD: "OFFBOARD", MODE_TAKEOFF: "AUTO.TAKEOFF", MODE_HOLD: "HOLD",
                  MODE_RTL: "AUTO.RTL", MODE_LAND: "AUTO.LAND", MODE_MISSION: "AUTO.MISSION",
                  MODE_ORBIT: "ORBIT", MODE_FOLLOW: "AUTO.FOLLOW_TARGET", MODE_DESCEND: "DESCEND"}
#: the modes a ground station or a scenario may ask for (DESCEND is a failsafe's, as in PX4)
REQUESTABLE_MODES = {key: name for key, name in MODE_NAMES_PX4.items() if key != MODE_DESCEND}
STICK_MODES = (MODE_STABILIZED, MODE_ALTCTL, MODE_POSCTL)
#: the modes whose setpoints come from the position controller (they need a position or a height estimate)
POSITION_MODES = (MODE_POSCTL, MODE_TAKEOFF, MODE_HOLD, MODE_RTL, MODE_LAND, MODE_MISSION, MODE_ORBIT, MODE_FOLLOW)


def px4_custom_mode(mode: int) -> int:
    """HEARTBEAT custom_mode of a mode key: main mode in bits 16-23, sub mode in bits 24-31."""
    return (mode & 0xFF) << 16 | ((mode >> 8) & 0xFF) << 24


def mode_key(main_mode: int, sub_mode: int) -> int:
    """The mode key of PX4's (main, sub) pair (the sub mode counts for AUTO, and for POSCTL's ORBIT)."""
    counts = main_mode == MODE_AUTO or (main_mode == MODE_POSCTL and sub_mode == SUB_ORBIT)
    return main_mode | (sub_mode << 8 if counts else 0)


def mode_of_custom(custom_mode: int) -> int:
    """The mode key of a HEARTBEAT / SET_MODE ``custom_mode`` (PX4 encoding)."""
    return mode_key((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
