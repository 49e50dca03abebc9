"""Port options shared by `quadsitl up` and `quadsitl run` (vehicle k offsets every base by k)."""
from __future__ import annotations

import argparse


def add_port_arguments(ap: argparse.ArgumentParser) -> None:
    """GCS port bases of the first vehicle (vehicle k adds k); shared by `up` and `run`."""
    ap.add_argument("--gcs-remote-port", type=int, help="GCS port of the first vehicle (default 14550 + instance)")
    ap.add_argument("--api-remote-port", type=int, help="offboard API port of the first vehicle (default 14540 + instance)")
    ap.add_argument("--gcs-port", type=int, help="firmware GCS link port of the first vehicle (default 18570 + instance)")
    ap.add_argument("--api-port", type=int, help="firmware offboard link port of the first vehicle (default 14580 + instance)")


def port_argv(a: argparse.Namespace, k: int) -> list[str]:
    """Firmware flags for vehicle k's GCS ports (only those given)."""
    out = []
    for flag, base in (("--gcs-port", a.gcs_port), ("--api-port", a.api_port)):
        if base is not None:
            out += [flag, str(base + k)]
    for flag, base in (("--gcs-remote", a.gcs_remote_port), ("--api-remote", a.api_remote_port)):
        if base is not None:
            out += [flag, f"127.0.0.1:{base + k}"]
    return out
