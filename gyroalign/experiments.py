"""The thesis's chapter-4 experiments as data.

Each experiment: a stop time and the parameter values that differ from the
cores' defaults, per component. The same data feed the monolithic chain
(``chain.run_chain(experiment.params, experiment.stop_time)``) and the SSP
parameter sets (``ssp/<name>/<component>.ssv``), so both run the same thing.
``with_seeds`` is the parameter set the findings test, the figures and the
benchmarks share (scoring: gyroalign/scoring.py). The chapter-4 experiments run
the thesis's choices (``_LITERAL``, ``FK_THESIS``); gyroalign/thesis/figures.py names
the improved variants beside them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from gyroalign import calibration, system
from gyroalign.thesis import alignment
from gyroalign_components.platform.core import BACKLASH, MODE_FREQUENCY, TRANSMISSION_FREQUENCY


@dataclass(frozen=True)
class Experiment:
    name: str
    figures: tuple[str, ...]  # thesis figure numbers reproduced
    description: str
    stop_time: float  # s
    params: dict = field(default_factory=dict)  # component -> {parameter: value}


_REST = {"scenario": "static"}
_PITCH = {"scenario": "pitch_sin"}
_NO_STATIC = {"static_mode": "off"}
_RAW = {"static_mode": "off", "lowpass": False}
# The thesis's choices: the gyro mounted as §3.1 aligns it (align_matrix = (I + M̂)⁻¹ of `gyroalign
# align`), static compensation offline from many rest runs (§3.2.1, §4.2; `gyroalign calibrate`), every
# dynamic window used from the rise (dyn_skip = 0), FK of the commanded joints (§4.4: FK "equals the
# theoretical value").
MOUNTED = calibration.read(calibration.MOUNTING)["compensator"]
OFFLINE = {"static_mode": "offline", **calibration.read(calibration.STATIC)["compensator"]}
_LITERAL = {**MOUNTED, **OFFLINE, "dyn_skip": 0}
FK_THESIS = {"fk_source": "command"}
_MOUNTED_RAW, _MOUNTED_NO_STATIC = {**MOUNTED, **_RAW}, {**MOUNTED, **_NO_STATIC}
_DYN1 = {**_LITERAL, "dyn1": True}
_DYN2 = {**_DYN1, "dyn2": True}  # dyn 2 as the thesis: start/end samples
_DYN2_MEANS = {**_DYN2, "dyn2_method": "window_means"}  # dyn 2 from consecutive window means
_FUZZY_EKF = {"mode": "thesis", "weighting": "thesis"}
DEG = 3.141592653589793 / 180.0
PROFILE = {"scenario": "cueing"}  # the shipped recorded-style profile (components/motion_profile/profiles/)
# The best chain (issue 12): static compensation online and the gyro alignment K̂⁻¹ of `gyroalign align`
# (mounting and scale factors, §3.1), the bias-augmented filter with the gyro's ARW, bias instability and
# RRW; the FK's coloured error (the shaping state: two resonators in series per axis), its white error in
# motion and the scale-factor uncertainty per axis frozen from `gyroalign study --tune` on its tuning
# seed pairs (results/estimators.md); measured there: the FK's error at rest (study.tuning.fk_rest_error: the FK
# is constant at rest, so fk_error_rest's minimum, 1e-9 rad)
# and the bias the static compensation leaves at the rise (study.tuning.bias_prior: 128.9 °/h RMS, bias_sigma0)
# and no low pass: its lag (2ζ/ω_n = 11 ms at 20 Hz) is a pure error of the rate where the plate rings, the
# band the filter must take from the gyro
BEST_COMPENSATOR = {"static_mode": "online", **calibration.read(calibration.FULL)["compensator"], "lowpass": False}
# the FK of the best chain takes the transmissions' play (backlash compensation, Platform.fk_backlash) and their
# quasi-static deflection (fk_compliance) out of the encoder values and puts the plate's structural modes'
# quasi-static deflection on its attitude (fk_mode), with the platform's default play, transmission and mode
# frequencies (a machine's reversal test and frequency sweep give them; benchmarks/fk_compensation.py)
BEST_PLATFORM = {"fk_backlash": list(BACKLASH), "fk_compliance": list(TRANSMISSION_FREQUENCY),
                 "fk_mode": list(MODE_FREQUENCY)}
SLIDER = 3  # the slowest transmission, slider s1's (TRANSMISSION_FREQUENCY[3], 3 Hz): yaw rings it
YAW = 2  # the body axis whose motion drives it (z)


def ring_lines(gain) -> dict:
    """bias_kf's ringing lines (fk_ring_*) of slider s1's transmission mode (the platform's default frequency
    and damping: a machine's frequency sweep gives both) on each attitude axis, driven by the motion about
    body axis z, with the SD per unit rate ``gain`` per attitude axis (s; 0: no line there)."""
    f, damping = TRANSMISSION_FREQUENCY[SLIDER], system.port("platform", "transmission_damping").start[SLIDER]
    return {"fk_ring_frequency": [[f if g > 0.0 and j == YAW else 0.0 for j in range(3)] for g in gain],
            "fk_ring_damping": [[damping] * 3] * 3,
            "fk_ring_gain": [[float(g) if j == YAW else 0.0 for j in range(3)] for g in gain]}


def ring_gains(kf: dict) -> list[float]:
    """ring_lines' ``gain`` of the estimator parameters ``kf`` (0 on every axis without lines)."""
    return [row[YAW] for row in kf.get("fk_ring_gain", [[0.0] * 3] * 3)]


BEST_KF = {"filter": "bias_kf", "fk_delay": [0.0] * 3, "fk_lead": [0.0] * 3,
           "fk_error": [0.01 * DEG] * 3, "fk_error_rest": [1e-9] * 3, "bias_sigma0": [6.250e-4] * 3,
           "scale_error": [0.005, 0.0, 0.0], "fk_error_rate": [0.0] * 3,
           "fk_colour": [0.07 * DEG, 0.1 * DEG, 0.07 * DEG], "fk_colour_order": 2, "fk_colour_frequency": [6.0] * 3,
           "fk_colour_damping": [0.25, 0.4, 0.25], **ring_lines([6e-4, 0.0, 1e-3])}
ADAPTIVE_KF = {**BEST_KF, "filter": "adaptive_bias_kf", "fk_error": [0.02 * DEG] * 3, "adapt_time": [2.0] * 3}

EXPERIMENTS = {
    e.name: e
    for e in (
        Experiment("rest_raw", ("4-1", "4-2"), "At rest: raw rates and the angles they integrate to", 60.0,
                   {"motion_profile": _REST, "compensator": _MOUNTED_RAW, "platform": FK_THESIS}),
        Experiment("rest_filtered", ("4-3", "4-4"), "At rest: low-pass filtered rates and quaternion angles", 60.0,
                   {"motion_profile": _REST, "compensator": _MOUNTED_NO_STATIC, "platform": FK_THESIS}),
        Experiment("pitch_nostatic", ("4-5", "4-6"), "Pitch sine, no static compensation", 60.0,
                   {"motion_profile": _PITCH, "compensator": _MOUNTED_NO_STATIC, "platform": FK_THESIS}),
        Experiment("pitch_static", ("4-7", "4-8"), "Pitch sine, static compensation", 60.0,
                   {"motion_profile": _PITCH, "compensator": _LITERAL, "platform": FK_THESIS}),
        Experiment("pitch_dyn1", ("4-9", "4-10"), "Pitch sine, static + dynamic compensation 1", 60.0,
                   {"motion_profile": _PITCH, "compensator": _DYN1, "platform": FK_THESIS}),
        Experiment("pitch_dyn2", ("4-11", "4-12"), "Pitch sine, static + dynamic compensation 1 and 2", 60.0,
                   {"motion_profile": _PITCH, "compensator": _DYN2, "platform": FK_THESIS}),
        Experiment("pitch_dyn2_means", (), "Pitch sine, static + dynamic compensation 1 and 2, slope from window means",
                   60.0, {"motion_profile": _PITCH, "compensator": _DYN2_MEANS, "platform": FK_THESIS}),
        Experiment("pitch_sin", ("4-13",), "Pitch sine, full compensation and the thesis's fuzzy EKF", 60.0,
                   {"motion_profile": _PITCH, "compensator": _DYN2, "fuzzy_ekf": _FUZZY_EKF, "platform": FK_THESIS}),
        Experiment("multisine", (), "Multisine motion with the pitch_sin estimator: dynamic compensation's limit",
                   60.0, {"motion_profile": {"scenario": "multisine"}, "compensator": _DYN2, "fuzzy_ekf": _FUZZY_EKF,
                          "platform": FK_THESIS}),
        *(Experiment(name, (), f"Alignment (§3.1): {scenario[:-4]} sine, raw gyro rates, no correction",
                     alignment.STOP_TIME, alignment.run_params(scenario)) for name, scenario in alignment.RUNS),
        *(Experiment(f"best_{name}", (), f"{what}, the best chain: static compensation, the FK without the "
                     "transmissions' play and deflection and the bias KF", 60.0,
                     {"motion_profile": motion, "compensator": BEST_COMPENSATOR, "fuzzy_ekf": BEST_KF,
                      "platform": BEST_PLATFORM})
          for name, what, motion in (("pitch_sin", "Pitch sine", _PITCH),
                                     ("multisine", "Multisine motion", {"scenario": "multisine"}),
                                     ("profile", "Recorded-style cueing profile", PROFILE))),
    )
}

DEFAULT = "pitch_sin"


def get(name: str) -> Experiment:
    """The experiment ``name``; KeyError listing the known ones."""
    if name not in EXPERIMENTS:
        raise KeyError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def with_seeds(name: str, seeds: tuple[int, int], overrides: dict | None = None) -> dict:
    """The chain parameters of experiment ``name`` with (gyro seed, platform seed) and per-component
    ``overrides`` ({component: {parameter: value}}) on top."""
    p = {k: dict(v) for k, v in get(name).params.items()}
    for comp, values in (overrides or {}).items():
        p[comp] = {**p.get(comp, {}), **values}
    p["gyro"] = {**p.get("gyro", {}), "seed": seeds[0]}
    p["platform"] = {**p.get("platform", {}), "seed": seeds[1]}
    return p
