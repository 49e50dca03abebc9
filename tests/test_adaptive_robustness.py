"""Adaptation safeguards, supervisor and bumpless switching, flown in lockstep by the in-process engine
(the two-process lockstep's log, byte for byte: tests/test_engine.py; the link is tested there and in
test_plant_link.py, not here)."""
import numpy as np

from gcs_tools.engine import fly_inprocess
from gcs_tools.logread import read_log

SQUARE = 'REF_MODE = 2\nREF_AMP_DEG = 5.0\nREF_PERIOD_S = 2.0\n'
NOISE = '[sensors]\nattitude_noise_rad = 1e-4\ngyro_noise_rad_s = 0.002\n'


def fly(tmp_path, name, text):
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    log = tmp_path / f"{name}.tlog"
    fly_inprocess(f, str(log), progress_s=1e9)
    return read_log(log)


def test_long_noisy_hover_keeps_estimate_and_covariance_bounded(tmp_path):
    d = fly(tmp_path, "hover", f"""[scenario]\nduration_s = 310.0\nseed = 7\n{NOISE}
[firmware.params]\nVEH_ARM_START = 1\nATT_MODE = 1\n{SQUARE}
[[firmware.schedule]]\nt_s = 10.0\nparams = {{ REF_MODE = 0 }}\n""")
    t = d.t
    assert t[-1] >= 309.9
    hover = t >= 10.0
    for axis in ("roll", "pitch"):
        j = d[f"{axis}_j_hat"][hover]
        assert np.abs(j / 0.01 - 1).max() <= 0.10, f"{axis}: J_hat {j.min():.5f}..{j.max():.5f}"
        trace = d[f"{axis}_p_trace"]
        assert trace.max() <= 1000.0 * (1 + 1e-6)                  # MIAC_P_MAX
    assert np.abs(np.degrees(d["roll_rad"][t >= 12.0])).max() < 1.0   # after the last square-wave plateau


def _mrac_disturbance(tmp_path, name, sigma):
    return fly(tmp_path, name, f"""[scenario]\nduration_s = 120.0\nseed = 3\n{NOISE}
[[events]]\nt_s = 1.2\ntype = "torque"\ntorque_nm = [0.25, 0.25, 0.0]
[firmware.params]\nVEH_ARM_START = 1\nATT_MODE = 2\nSUP_ENABLE = 0\nMRAC_SIGMA = {sigma}\n{SQUARE}""")


def test_mrac_gains_stay_bounded_under_disturbance_and_noise(tmp_path):
    d = _mrac_disturbance(tmp_path, "mrac_dist", 0.05)
    k = d["roll_mrac_k_angle"]
    k60, k120 = k[5999], k[-1]
    assert np.all(np.isfinite(k)) and k.max() < 0.04 / 0.25 * 100        # well inside the J_MAX box
    assert abs(k120 - k60) / k60 < 0.05, f"gain drifts {k60:.2f} -> {k120:.2f}"
    # without sigma-modification the same flight drifts: the safeguard is what bounds it
    d0 = _mrac_disturbance(tmp_path, "mrac_dist_nosigma", 0.0)
    k0 = d0["roll_mrac_k_angle"]
    assert k0[-1] > 1.15 * k0[5999]


def _gamma10(tmp_path, name, safeguards: bool):
    off = "" if safeguards else "MRAC_PROJ = 0\nMRAC_SIGMA = 0.0\nSUP_ENABLE = 0\n"
    return fly(tmp_path, name, f"""[scenario]\nduration_s = 20.0\n
[firmware.params]\nVEH_ARM_START = 1\nATT_MODE = 2\nMRAC_GAMMA = 10.0\n{off}{SQUARE}REF_START_S = 0.5\n""")


def test_mrac_high_gain_diverges_without_safeguards_and_not_with_them(tmp_path):
    raw = _gamma10(tmp_path, "g10_raw", False)
    assert np.abs(np.degrees(raw["roll_rad"])).max() > 20.0
    safe = _gamma10(tmp_path, "g10_safe", True)
    assert np.abs(np.degrees(safe["roll_rad"])).max() < 20.0
    assert np.abs(np.degrees(safe["pitch_rad"])).max() < 20.0
    falls = [text for _, text in safe.events if "fallback" in text]
    assert falls and "MRAC fallback to fixed" in falls[0]
    assert safe["fallback"][-1] == 1.0 and safe["roll_mode"][-1] == 0.0


def test_switching_fixed_miac_mrac_fixed_is_bumpless(tmp_path):
    d = fly(tmp_path, "switch", f"""[scenario]\nduration_s = 12.0\n
[firmware.params]\nVEH_ARM_START = 1\nATT_MODE = 0\n{SQUARE}
[[firmware.schedule]]\nt_s = 3.5\nparams = {{ ATT_MODE = 1 }}
[[firmware.schedule]]\nt_s = 6.5\nparams = {{ ATT_MODE = 2 }}
[[firmware.schedule]]\nt_s = 9.5\nparams = {{ ATT_MODE = 0 }}\n""")
    t = d.t
    modes = d["roll_mode"]
    switches = np.where(np.diff(modes) != 0)[0] + 1
    assert [modes[k] for k in switches] == [1.0, 2.0, 0.0]
    for name in ("u2_n", "u3_n"):
        u = d[name]
        du = np.abs(np.diff(u))
        for k in switches:
            normal = du[k - 11:k - 1].max()       # how far u moved per iteration just before
            jump = abs(u[k] - u[k - 1])
            assert jump <= normal + 1e-6, f"{name} jumps {jump:.4g} N at t={t[k]:.2f} s (normal {normal:.4g})"
    assert np.abs(np.degrees(d["roll_rad"] - d["roll_ref_rad"]))[t > 11.8].max() < 0.1   # end of the last plateau
