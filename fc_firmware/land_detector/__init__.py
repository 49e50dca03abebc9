"""The land detector (PX4's land_detector): ground contact, maybe landed, landed."""
