"""Optional compiled build: the per-iteration modules compiled to C extensions with mypyc.

Everything about the package is in pyproject.toml; this file only adds extension modules, and
only when asked:

    QUADSITL_COMPILE=1 python3 -m pip install --no-build-isolation '.[compile]'

(``--no-build-isolation``: the build uses the mypy installed here; the ``compile`` extra brings
it). The same source, compiled; the onboard logs are byte-identical to the pure-Python build's
(``tests/test_compiled.py``), and the in-process engine runs about twice as fast
(docs/benchmarks.md). Without QUADSITL_COMPILE the package is pure Python, as always. Not for
editable installs: compiled modules beside the sources would shadow later edits of them.
"""
from __future__ import annotations

import os

from setuptools import setup

#: the modules every loop iteration runs (pure units and their wiring), compiled when asked.
#: Not compiled: parameter tables and configuration (they keep Python's int/float distinction,
#: which mypyc's float type erases), process shells with sockets, command-line tools.
COMPILED = [
    "simlink/geo.py", "simlink/rotation.py", "simlink/wire.py",
    "sitl_plant/atmosphere.py", "sitl_plant/hil_link.py", "sitl_plant/integrator.py", "sitl_plant/model.py",
    "sitl_plant/sensors.py", "sitl_plant/simulator.py", "sitl_plant/vehicle.py",
    "fc_firmware/autopilot.py", "fc_firmware/battery.py", "fc_firmware/commander.py", "fc_firmware/estimate_monitor.py",
    "fc_firmware/flight_controller.py", "fc_firmware/flightlog.py", "fc_firmware/land_detector.py",
    "fc_firmware/manual_tasks.py", "fc_firmware/navigator.py", "fc_firmware/position_setpoints.py",
    "fc_firmware/sample_gate.py", "fc_firmware/schedule.py", "fc_firmware/setpoints.py",
    "fc_firmware/control/attitude.py", "fc_firmware/control/filters.py", "fc_firmware/control/height.py",
    "fc_firmware/control/miac.py", "fc_firmware/control/mixer.py", "fc_firmware/control/mrac.py",
    "fc_firmware/control/position.py", "fc_firmware/control/reference.py", "fc_firmware/control/rls.py",
    "fc_firmware/control/supervisor.py", "fc_firmware/control/tilt_axis.py", "fc_firmware/control/trajectory.py",
    "fc_firmware/control/yaw.py",
]


def ext_modules() -> list:
    if os.environ.get("QUADSITL_COMPILE", "0") != "1":
        return []
    from mypyc.build import mypycify      # the compile extra (mypy); only needed for this build

    return mypycify(COMPILED, opt_level="3")


setup(ext_modules=ext_modules())
