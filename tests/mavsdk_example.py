"""Run one of MAVSDK-Python's own examples (tests/data/mavsdk_examples/, unmodified) against
`quadsitl up --realtime`, as a user would: the vehicle on its default ports (the example listens on
udpin://0.0.0.0:14540). Run by test_failure_injection.py in a private network namespace, so the
fixed ports meet nothing else. Prints one JSON RESULT line: the example's exit code (None: still
running at the timeout, then stopped), its output, the vehicle's log.

    python3 tests/mavsdk_example.py EXAMPLE LOG_DIR TIMEOUT_S
"""
import json
import os
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def main() -> None:
    example, log_dir, timeout_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
    up = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "up", "--realtime", "--log-dir", log_dir],
                          cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          start_new_session=True)
    result: dict = {}
    try:
        time.sleep(3.0)                                 # the vehicle's links open
        script = os.path.join(HERE, "data", "mavsdk_examples", example)
        ex = subprocess.Popen([sys.executable, script], cwd=log_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, start_new_session=True)
        try:
            out, _ = ex.communicate(timeout=timeout_s)
            result["returncode"] = ex.returncode
        except subprocess.TimeoutExpired:
            os.killpg(ex.pid, signal.SIGKILL)
            out, _ = ex.communicate()
            result["returncode"] = None
        result["output"] = out[-20_000:]
    finally:
        stop(up)
        result["up_stderr"] = up.stderr.read()[-4000:] if up.stderr else ""
        result["logs"] = sorted(os.path.join(log_dir, f) for f in os.listdir(log_dir) if f.endswith(".tlog"))
    print("RESULT " + json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
