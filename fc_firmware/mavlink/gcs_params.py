"""Parameters of the ground-station link (used by fc_firmware.mavlink.protocol)."""
from fc_firmware.params import Param, ParamGroup

PARAMS = ParamGroup("GCS", [
    Param("GCS_HB_LOSS_T", 10.0, 0.5, 600.0, "s", "GCS heartbeat silence counted as a lost link (as COM_DL_LOSS_T)"),
    Param("GCS_LOSS_ACT", 0, 0, 1, "", "on GCS link loss: 0 report only (PX4's default), 1 HOLD", integer=True),
])
