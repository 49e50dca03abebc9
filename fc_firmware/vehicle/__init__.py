"""The vehicle's wiring: the autopilot (one step per iteration around the inner loop), the inner
loop itself, the state it flies on and the sample times it runs on, the scenario schedule, and the
process shell with its links (firmware_process)."""
