"""One of MAVSDK-Python's own examples (vendored unmodified in tests/clients/) against a fresh
`quadsitl up --realtime` vehicle, as a user runs them. Run by tests/test_mavsdk_examples.py in a
private network namespace: the examples connect to the fixed udpin://0.0.0.0:14540 and start
their own mavsdk_server on its fixed gRPC port, which there meet nothing else.

``python3 tests/mavsdk_example.py NAME LOG_DIR [TIMEOUT_S]``: the vehicle's log in
LOG_DIR/vehicle1.tlog; prints one JSON RESULT line (the example's exit code and output).
"""
import json
import os
import subprocess
import sys

sys.path.insert(0, os.path.dirname(__file__))

from gcs_fixtures import start_vehicle  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SCENARIO = os.path.join(HERE, "..", "sitl_plant", "scenarios", "hover.toml")
EXAMPLE_PORT = 14540                     # where every MAVSDK example connects


def main() -> None:
    name, log_dir = sys.argv[1], sys.argv[2]
    timeout_s = float(sys.argv[3]) if len(sys.argv) > 3 else 150.0
    out: dict = {"example": name}
    v = start_vehicle(SCENARIO, log_dir, "--realtime", api_port=EXAMPLE_PORT)
    try:
        run = subprocess.run([sys.executable, "-W", "ignore", os.path.join(HERE, "clients", f"{name}.py")],
                             capture_output=True, text=True, timeout=timeout_s, cwd=log_dir)
        out.update(exit=run.returncode, stdout=run.stdout.splitlines(), stderr=run.stderr[-3000:])
    except subprocess.TimeoutExpired as exc:
        out.update(exit=None, stdout=(exc.stdout or b"").decode(errors="replace").splitlines(),
                   timeout_s=timeout_s)
    finally:
        v.stop()
    out["vehicle_exit"] = v.proc.returncode
    print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
