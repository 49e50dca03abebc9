"""Setpoints: the types the controllers take (types), and the parsers of what sets them: attitude
targets and sticks (attitude_targets), offboard position targets (position_targets), the stick
modes' tasks (manual_tasks)."""
