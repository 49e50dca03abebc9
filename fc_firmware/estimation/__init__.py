"""Onboard state estimation from HIL_SENSOR and HIL_GPS (pure units): input validation
(:mod:`.inputs`), attitude (:mod:`.attitude`), position and velocity (:mod:`.position`), health and
failsafe decisions (:mod:`.health`), and the wiring of the four (:mod:`.estimator`)."""
