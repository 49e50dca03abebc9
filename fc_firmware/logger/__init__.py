"""The onboard log (PX4's logger): the writer, its named records, the loop statistics."""
