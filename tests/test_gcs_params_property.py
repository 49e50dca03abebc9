"""Property test of the parameter path: whatever PARAM_SET arrives, the table stays valid (pure)."""
import math

from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as M

from fc_firmware.vehicle.autopilot import Autopilot
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.mavlink.param_service import decode_param
from fc_firmware.mavlink.protocol import GroundStationProtocol

FC = Autopilot(make_param_table())
NAMES = [p.name for p in FC.params]


@given(st.one_of(st.sampled_from(NAMES), st.text(min_size=0, max_size=16)),
       st.floats(allow_nan=True, allow_infinity=True, width=32), st.integers(0, 12))
@settings(max_examples=500)
def test_any_param_set_leaves_every_value_finite_and_in_range(name, raw, ptype):
    proto = GroundStationProtocol(FC)
    msg = M.MAVLink_param_set_message(1, 1, name.encode("utf-8", "ignore")[:16], raw, ptype)
    decoded = M.MAVLink(None).decode(bytearray(msg.pack(M.MAVLink(None, 255, 190))))   # as it arrives
    replies = proto.handle(decoded, 0)
    for p in FC.params:
        v = FC.params[p.name]
        assert math.isfinite(v) and p.minimum <= v <= p.maximum
        assert type(v) is (int if p.integer else float)      # integers stay int end to end
    values = [r.msg for r in replies if r.msg.get_type() == "PARAM_VALUE"]
    if decoded.param_id in FC.params:
        assert values and all(decode_param(m.param_value, m.param_type) == FC.params[m.param_id] for m in values)
