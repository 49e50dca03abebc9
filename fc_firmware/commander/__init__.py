"""The commander (PX4's commander): arming, the flight modes and the one gate every mode change
goes through (modes, transitions), the failsafes, the battery and the plant-link watch."""
