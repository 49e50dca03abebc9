"""The plant link's message contract: what the flags of HIL_ACTUATOR_CONTROLS mean (PX4's convention).

Plant -> firmware once per sample: HIL_SENSOR, HIL_GPS (only when a fix is due), then
HIL_STATE_QUATERNION, all with the same ``time_usec`` (simulation time, integer us). Firmware -> plant once per sample:
HIL_ACTUATOR_CONTROLS echoing that ``time_usec``, ``controls[0..3]`` = omega_i / omega_max in
[0, 1], ``mode`` with :data:`ARMED_BIT`, ``flags`` with :data:`LOCKSTEP_FLAG`. docs/architecture.md
has the field-by-field table.
"""
from pymavlink.dialects.v20 import common as mavlink2

ARMED_BIT = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED     # HIL_ACTUATOR_CONTROLS.mode: motors may spin
LOCKSTEP_FLAG = 1                                   # HIL_ACTUATOR_CONTROLS.flags bit 0: lockstep
