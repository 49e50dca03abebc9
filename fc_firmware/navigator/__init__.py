"""The navigator (PX4's navigator): the auto modes' tasks (take-off, hold and goto, land, RTL),
the geofence and the missions (storage, transfer, validation, the executor)."""
