"""Learned ego-velocity front ends: UNRIO velocity / Doppler (+ dedicated Doppler uncertainty) and GRT.

:class:`NetworkVelocityEstimator` (``branch``, weights, radar) runs the network on IQ frames
(:meth:`~NetworkVelocityEstimator.infer`) and turns its outputs into a velocity and covariance with one of
three read-outs (:meth:`~NetworkVelocityEstimator.readout`):

=============== ================== =================================================================
branch          source name        ``default`` read-out
=============== ================== =================================================================
``velocity``    ``unrio-velocity`` velocity head; ``cov = diag(exp(ℓ_v))`` (per-axis log-variance head)
``doppler``     ``unrio-doppler``  WLS over the Doppler image, weights ``exp(−ℓ_r)`` (depth log-variance,
                                   paper §III-D); ``cov = s_r·(DᵀWD)⁻¹``
``doppler-unc`` ``unrio-doppler-   same WLS with weights ``exp(−ℓ_d)`` from the dedicated Doppler
                unc``              log-variance output; ``cov = s_d·(DᵀWD)⁻¹``
``grt``         ``grt``            velocity head of the GRT baseline; fixed ``cov = 0.01·I`` (m²/s²)
=============== ================== =================================================================

Doppler branches also offer ``uniform`` (OLS on the Doppler image, ``cov = (DᵀD)⁻¹`` over the visible bins:
paper Table III, "no learned uncertainty anywhere") and ``unc`` (the ``doppler-unc`` read-out of a
``doppler`` checkpoint). ``s`` is the covariance scale fitted after stage 3 (stored in the checkpoint; 1 if
absent). Every UNRIO branch also offers ``refined`` (and Doppler checkpoints ``unc-refined``): the ``default``
(``unc``) read-out as the prior of :class:`unrio.velocity.refine.SpectralRefiner` on the same pass's cube —
the read-out the methods table uses; its covariance scale :data:`REFINE_COV_SCALE` is fitted on validation
scenes, and the measurement's ``info['refine']`` says whether it refined, answered "at rest" or kept the prior
(and why; counts in :meth:`NetworkVelocityEstimator.refine_counts` and the front end's ``describe()``); a prior kept in
an interval the IMU track picked carries the head's Σ grown by :data:`KEPT_PRIOR_SIGMA_MPS` (:data:`KEPT_PRIOR`). :class:`NetworkFrontEnd` is the :class:`~unrio.velocity.measurement.FrontEnd`: one read-out of one
estimator; several front ends over the same estimator share one network pass per frame.
Front end of the network: :class:`unrio.radar.spectrum_torch.TorchSpectrum` with the model preset's angle
padding and range crop. Default weights: the shipped file for the radar preset in
:func:`unrio.resources.weights_dir`.
"""

from __future__ import annotations

import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from unrio.errors import ConfigError, EstimationError, ModelError
from unrio.geometry import uniform_covariance, wls_velocity
from unrio.model.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from unrio.model.config import load_model_config
from unrio.model.losses import directions
from unrio.model.network import UnrioNet
from unrio.radar.config import RadarConfig, preset
from unrio.radar.spectrum_torch import TorchSpectrum
from unrio.resources import weights_dir
from unrio.types import ImuSamples
from unrio.velocity.imu_track import ImuTrack, ImuTrackSettings
from unrio.velocity.measurement import Frame, FrontEnd, Measurement, Rejection, VelocityMeasurement
from unrio.velocity.pitch_calib import PitchCalibration
from unrio.velocity.refine import PriorTrack, RefineSettings, SpectralRefiner

log = logging.getLogger(__name__)

Readout = Literal["default", "uniform", "unc", "refined", "unc-refined"]

#: covariance scale of the refined read-outs (radar preset → (branch, prior read-out) → ``RefineSettings.cov_scale``),
#: fitted on the VALIDATION split only (``benchmarks/eval_velocity.py --split val --stride 2`` over indoor-forward,
#: indoor-lateral, indoor-dynamic (val traces 0–3: 8 s + 3 × 15 s) and outdoor-fast (0–2: 8 s + 2 × 20 s), every
#: 2nd radar frame, every 2nd frame evaluated): the robust fit median(e²/σ²) / median(χ²₁) over x, y of the frames
#: the refiner answered ("refined"), pooled over the four suites (the script's "pooled scale fit … [all]" line,
#: :func:`eval_velocity.pooled_scale_fit`): new scale = the run's scale × factor, rerun with ``--fresh`` (OUT/raw keeps
#: the refined answers of the scale they were run with), until the factor is within
#: 1 ± 0.03. Refitted 2026-12-20 (H7) with the azimuth offset term in Σ (``RefineSettings.azimuth_phase_sigma_deg``):
#: 8.44 / 10.04 / 10.56 × 1.061 / 0.955 / 0.972 → 8.96 / 9.59 / 10.27, rerun: factors 1.010 / 0.979 / 0.994.
#: Keyed by radar preset: ``"default"`` holds every preset without its own entry (the IQ1M presets, where the fit
#: above pools iq1m-indoor and iq1m-outdoor); a preset's own table lists only the read-outs whose pooled fit on that
#: preset's val traces differs (the rest fall back to ``"default"``). ColoRadar (val: coloradar-longboard and
#: coloradar-handheld traces 0–2, 15 s, ``--suites coloradar-longboard coloradar-handheld``): velocity 1.825 over
#: 8.44 → 15.4 (Doppler 1.015, Doppler-unc 0.935: the default's); one step only: its y is the overconfident network
#: prior's in the fusion, which the scale does not reach (y factor 3.6 → 3.2 while x 1.23 → 0.79; next step would say
#: 1.41), see benchmarks/RESULTS_refine.md 2026-12-20 (H7). Look-up: :func:`refine_cov_scale`. The Doppler branch's
#: ``unc`` read-out is the Doppler-unc branch's default one (the same network pass and Doppler-log-variance WLS): it
#: has no entry of its own but the alias :data:`_COV_SCALE_ALIAS`, so a refit updates both.
#: Refitted again 2026-12-20 (third session) for the IMU-propagated track (:data:`IMU_TRACK`, now the read-outs'
#: default, which changes the dynamic and outdoor answers): 8.96 / 9.59 / 10.27 × 0.879 / 0.821 / 0.855 → 7.87 / 7.88
#: / 8.78, rerun: velocity 0.982 (kept), Doppler 0.920 and Doppler-unc 0.912 → 7.25 / 8.01, rerun 0.986 / 0.977; ColoRadar
#: velocity 15.4 × 1.218 → 18.75 (one step, the same y caveat). ColoRadar velocity refitted 2026-12-20 (H16) with its
#: prior fused in v_z only (:data:`REFINE_SETTINGS`), which removes that caveat: per-axis val factors x / y 0.65 / 2.91
#: (the prior's σ_y in the fused answer) → 0.58 / 0.59 at 18.75; 18.75 × 0.569 → 10.67 × 0.890 → 9.49 × 0.966 → 9.16,
#: rerun 0.969 (x / y 1.17 / 0.81). Stopped there: the factor moves little with the scale (on longboard rides the
#: unscaled azimuth-offset term carries most of σ_y), benchmarks/RESULTS_refine.md H16.
#: 2026-12-21: the ColoRadar velocity file retrained on the ColoRadar stream (H17) — its pooled val factor 0.925 at
#: 9.16 → 8.47, rerun: see benchmarks/RESULTS_model.md H17.
#: 2026-12-21 (H21): the iq1m-outdoor velocity read-out with the refiner's cell residual model (:data:`RESIDUAL_MODEL`)
#: has its own entry, fitted on the outdoor-fast val rides with the model on: 9.46 × 1.036 → 9.80
#: (benchmarks/RESULTS_refine.md H21).
#: 2026-12-21 (H26a): with the H23/H24 read-out the protocol reads iq1m-indoor 0.834 at 7.87 and iq1m-outdoor 1.058 at
#: 9.80; the refit (5.75 / 10.37, factors 0.993 / 0.975) made the 48 indoor val trajectories no better (RPE 1.005×,
#: RPE ≤ PC 33 → 32) and outdoor APE 1.013×: not kept (benchmarks/RESULTS_refine.md H26a).
REFINE_COV_SCALE: dict[str, dict[tuple[str, str], float]] = {
    "default": {("velocity", "default"): 7.87, ("doppler", "default"): 7.25, ("doppler-unc", "default"): 8.01},
    "iq1m-outdoor": {("velocity", "default"): 9.80},
    "coloradar": {("velocity", "default"): 8.47},
}
#: per-axis factors (radar x, y, z) on the σ of the Σ a refined read-out emits: ``Σ → D Σ D``, ``D = diag(f)``, applied
#: after the IMU track has used the unscaled Σ (the track and the answers are unchanged; only the pose graph and the
#: reported coverage see it). Keyed as :data:`REFINE_COV_SCALE` (preset → (branch, prior)); look-up
#: :func:`emitted_sigma_axis_scale`; not listed → none. The IQ1M velocity read-outs' σ_z: fitted on the shipped file's
#: 96 indoor + 7 outdoor-fast val traces — the factors that put both ≤1σ in 0.60–0.76 and ≤2σ in 0.90–0.98 were indoor
#: 0.70–0.83 pooled, 0.75–0.94 dynamic, 0.72–0.95 forward, none on lateral (|e_z|/σ_z: q68 0.12, q95 1.42, a spike and a
#: tail), outdoor-fast 0.45–0.59; x and y bands hold 1. Val after (H35z, runs/h35/RULE-z.md, decided on trajectories:
#: indoor summed RPE 1.0018×, APE 1.0086×, outdoor-fast APE 0.91×): indoor ≤1σ / ≤2σ z 0.815 / 0.963 → 0.746 / 0.928,
#: outdoor-fast 0.924 / 0.996 → 0.719 / 0.932, lateral 0.922 → 0.903 (benchmarks/RESULTS_model.md).
EMITTED_SIGMA_AXIS_SCALE: dict[str, dict[tuple[str, str], tuple[float, float, float]]] = {
    "iq1m-indoor": {("velocity", "default"): (1.0, 1.0, 0.79)},
    "iq1m-outdoor": {("velocity", "default"): (1.0, 1.0, 0.52)},
}
#: the refiner's cell residual model (:meth:`~unrio.velocity.refine.SpectralRefiner.cell_scale`) with the σ measured on
#: val cells at the true velocity (σ_uy 0.01; σ_uz 0.06, the robust core): on for the iq1m-outdoor velocity read-out
#: (:data:`REFINE_SETTINGS`). Val, refined velocity (benchmarks/RESULTS_refine.md H21): outdoor-fast x / y RMSE 0.649 /
#: 0.518 → 0.523 / 0.400 (frames below 3 v_max 0.115 / 0.138 → 0.031 / 0.042) and its 7 trajectories better (summed
#: RPE of the 23 val traces 0.665 → 0.628). Indoor it lowered the per-frame RMSE too (dynamic x 0.141 →
#: 0.079) but made the 16 indoor val trajectories worse (geometric-mean APE up, forward-val-002 RPE 0.010 → 0.045),
#: with the old scale as with a refitted one: not listed for iq1m-indoor.
RESIDUAL_MODEL: dict[str, float] = {"azimuth_sigma_sine": 0.01, "elevation_sigma_sine": 0.06}
#: the iq1m-indoor velocity read-out's cell direction model (``RefineSettings.elevation_spread_sine``: in the final passes
#: a cell's ``u_x`` is the conditional mean given its monopulse sine; benchmarks/RESULTS_refine.md H23): the s with zero
#: mean unfused speed error on the val forward moving frames (−0.24 … −0.58 % per trace → −0.04 % mean). Alone it did
#: not carry into the trajectories, because the forward z bias had been offsetting the speed bias through the planar
#: back end; with the pitch calibration on (:data:`PITCH_CALIB`) the pair was decided on 48 indoor val traces under a
#: rule declared first: geometric-mean APE 0.0111 → 0.0101, summed RPE(10 m) 2.136 → 2.007 (better on each of the three
#: 16-trace sets). The Doppler read-outs keep the centroid directions (not decided).
INDOOR_ELEVATION_SPREAD_SINE = 0.07
#: the iq1m-indoor velocity read-out's σ_z floor while the trace's pitch fit is active (:data:`PITCH_CALIB_ROWS`, H24)
INDOOR_CALIBRATED_Z_FLOOR_MPS = 0.0
#: radar preset → (branch, prior read-out) → the :class:`~unrio.velocity.refine.RefineSettings` fields of that refined
#: read-out that differ from the defaults (besides ``cov_scale``, :data:`REFINE_COV_SCALE`); what is not listed takes
#: the defaults (look-up: :func:`refine_settings`). ColoRadar velocity: the network prior enters the fusion in ``v_z``
#: only (``fuse_prior_axes``; it still gates in all three). Its velocity head's σ_y is far too small on longboard rides: held-out val (3 traces, refined frames) median σ_y 0.011 m/s against
#: a y RMSE of 0.040–0.042 per trace (≤1σ 0.16–0.25), while the refined answer alone has y RMSE 0.022–0.038 with
#: σ_y 0.040–0.045; the full product took the prior's y (RMSE 0.038–0.042, ≤1σ 0.19–0.31), and no refined-Σ scale
#: reached it. Val, z only + the refit scale: longboard y RMSE 0.036 → 0.025, ≤1σ / ≤2σ y 0.37 / 0.58 → 0.81 / 0.97, x
#: 0.88 / 1.00 → 0.77 / 0.96; handheld y 0.72 / 0.92 → 0.70 / 0.89 (benchmarks/RESULTS_refine.md H16). Not measured
#: here, so not listed: the Doppler read-outs (their prior is the Doppler WLS, ColoRadar longboard test y ≤1σ 0.78 in H7)
#: and the iq1m-indoor preset (the full product; val answers bit-identical with this table); iq1m-outdoor: the
#: residual model (:data:`RESIDUAL_MODEL`). iq1m-indoor velocity: the cell direction model
#: (:data:`INDOOR_ELEVATION_SPREAD_SINE`, H23) and the row calibration's σ_z floor (:data:`PITCH_CALIB_ROWS`, H24).
REFINE_SETTINGS: dict[str, dict[tuple[str, str], dict[str, object]]] = {
    "iq1m-indoor": {("velocity", "default"): {"elevation_spread_sine": INDOOR_ELEVATION_SPREAD_SINE,
                                              "calibrated_z_floor_mps": INDOOR_CALIBRATED_Z_FLOOR_MPS}},
    "iq1m-outdoor": {("velocity", "default"): dict(RESIDUAL_MODEL)},
    "coloradar": {("velocity", "default"): {"fuse_prior_axes": (2,)}},
}
#: radar preset → the :class:`~unrio.velocity.refine.RefineSettings` fields of the cells' direction model
#: (``elevation_shrink`` k, ``elevation_spread_sine`` s: in the final passes the cells' ``u_x`` is the conditional mean
#: given their monopulse elevation sine), for every refined read-out of that preset (the cells are the spectrum's, not
#: the branch's; a read-out's own :data:`REFINE_SETTINGS` entry overrides). EMPTY by default (measured 2026-12-21, H23,
#: benchmarks/RESULTS_refine.md): the refined read-out's speed is biased low on val indoor forward (−0.24 … −0.58 % per
#: trace, unfused), cells mixing elevations (floor and ceiling) being the cause, and ``{"elevation_spread_sine": 0.07}``
#: for iq1m-indoor removes it on average (−0.04 %) and made 3 of 4 val forward trajectories better (APE 0.0194 → 0.0058
#: on forward-val-003), but the traces differ in their own bias (val dynamic-000 +0.01 % without it) and the 16 indoor
#: val trajectories were not better by the declared rule (geometric-mean APE 0.0067 → 0.0068, summed RPE 0.198 →
#: 0.197; on two more val sets of 16: 0.0125 / 1.060 → 0.0112 / 1.019 and 0.0155 / 0.861 → 0.0156 / 0.871); with H21's
#: residual model as well, worse (0.0069, 0.209). With the pitch calibration on it carries: the iq1m-indoor VELOCITY
#: read-out has it in :data:`REFINE_SETTINGS` (:data:`INDOOR_ELEVATION_SPREAD_SINE`); this per-preset table stays empty.
CELL_DIRECTION_MODEL: dict[str, dict[str, float]] = {}
#: (branch, prior read-out) → the ``REFINE_COV_SCALE`` key it shares
_COV_SCALE_ALIAS = {("doppler", "unc"): ("doppler-unc", "default")}

#: whether the refined read-outs' front ends use the IMU-propagated track (:mod:`unrio.velocity.imu_track`) on
#: traces with an IMU (else, and on traces without one, the last-answer :class:`~unrio.velocity.refine.PriorTrack`).
#: On: held-out val (``eval_velocity.py --split val --stride 2 --imu-track``) outdoor-fast x RMSE 4.09 → 0.41 m/s,
#: indoor forward / lateral unchanged, indoor-dynamic x 0.485 → 0.166, ColoRadar longboard x 0.453 → 0.332
#: (benchmarks/RESULTS_refine.md 2026-12-20 H10)
IMU_TRACK = True
#: the refined read-outs' answers corrected by the per-trace pitch fitted against the IMU (unrio.velocity.pitch_calib)
#: on traces with an IMU track, on the radar presets in :data:`PITCH_CALIB_PRESETS` (:func:`pitch_calib_default`).
#: Per frame it does what it is for — held-out val, refined UNRIO-velocity, live (``eval_velocity.py --split val
#: --stride 2 --pitch-calib`` against ``--no-pitch-calib``), z RMSE / bias: forward 0.020 / −0.006 → 0.020 / +0.004,
#: dynamic 0.044 → 0.038, outdoor-fast 0.161 / +0.018 → 0.117 / +0.012; x and y unchanged; test forward z bias
#: −0.029 → −0.008 (RESULTS_refine.md H14). Off from 2026-12-20 to 2026-12-21: on the 23 heldout val traces the
#: trajectories got worse (``unrio run … --mode 2d``: geometric-mean APE 0.0101 → 0.0109 m, summed RPE(10 m) 0.670 →
#: 0.680). On 2026-12-21 (H23) it was run, under a rule declared first, on 38 val traces generated for it (val-split
#: scenes of global seeds 1 and 2: 32 indoor, 6 outdoor-fast; never run with it before): geometric-mean APE 0.0209 →
#: 0.0207, summed RPE 3.427 → 3.425 (indoor 0.0139 / 1.921 → 0.0136 / 1.905, outdoor 0.1843 / 1.506 → 0.1891 /
#: 1.519) — trajectories neutral, so it is ON for the IQ1M presets. ColoRadar was not in that test: off there
#: (its per-frame val z: longboard 0.118 → 0.095, handheld 0.050 → 0.052). False switches it off everywhere.
PITCH_CALIB = True
#: the radar presets on which :data:`PITCH_CALIB` applies by default
PITCH_CALIB_PRESETS: frozenset[str] = frozenset({"iq1m-indoor", "iq1m-outdoor"})
#: the refined front ends hand the refiner the pitch fit's row-offset factor (σ_p / prior σ once the fit is active,
#: :meth:`~unrio.velocity.pitch_calib.PitchCalibration.row_offset_scale`); a read-out that opts in
#: (``RefineSettings.calibrated_z_floor_mps`` set, :data:`REFINE_SETTINGS`: the iq1m-indoor velocity read-out) scales
#: its rows' offset σ_b by it and floors σ_z there instead: the covariance stops counting the offset the correction
#: removed. 2026-12-21 (H24, benchmarks/RESULTS_refine.md), moving frames: z 1σ coverage was 0.91 forward / 0.93
#: dynamic / 1.00 lateral on 32 val traces (the issue's band 0.60–0.76) → 0.75 / 0.79 / 0.96, trajectories 1 % better
#: (geometric-mean APE 0.0129 → 0.0127, summed RPE 1.840 → 1.822); for iq1m-outdoor it made the 7 outdoor-fast val
#: trajectories worse (APE 0.0272 → 0.0312): not listed there. False: no front end passes it.
PITCH_CALIB_ROWS = True


def pitch_calib_default(radar_preset: str) -> bool:
    """Whether a refined read-out on ``radar_preset`` corrects its answers by the per-trace pitch when the run does
    not say (:data:`PITCH_CALIB` and the preset in :data:`PITCH_CALIB_PRESETS`)."""
    return bool(PITCH_CALIB) and radar_preset in PITCH_CALIB_PRESETS

#: what a refined read-out emits on a frame where the refiner KEPT the prior while an anchored IMU track picked the
#: interval (``info['refine']`` a gate reason such as ``weak_support``, ``RefineResult.picked``): the network prior
#: moved into the track's interval, whose covariance is the network head's own ``diag(exp(ℓ_v))`` (no
#: ``REFINE_COV_SCALE``: that scale is the refined answers'). ``"keep"``: that prior as it is; ``"inflate"``: its Σ
#: plus ``diag(KEPT_PRIOR_SIGMA_MPS²)`` (``info['refine_kept_sigma_mps']``); ``"reject"``: a
#: :class:`~unrio.velocity.measurement.Rejection` ``refine_kept:<reason>`` (counted by the runner; the back end coasts
#: on the IMU for that frame). Frames kept without a picked interval are left as they are (none on val: every kept
#: frame below was in a picked interval). Chosen 2026-12-20 (H15, issue #12) on the val split, ``unrio-velocity``
#: through the pose graph (every frame; outdoor-fast val 000–006, indoor-dynamic val 000–007): the kept frames (199
#: of 1080 outdoor-fast, 37 of 1130 indoor-dynamic, all picked) are heavy-tailed — the head's σ is large on most
#: (median σ_x 1.86 m/s outdoor) but confident on a few wrong ones (within-interval x errors of 1.3–1.7 m/s at
#: σ_x 0.4–0.6, indoor ``prior_disagreement`` frames at σ 0.03–0.06): ≤2σ x / y 0.88 / 0.97 pooled, indoor-dynamic
#: 0.76 / 0.78. End to end the three policies are within 0.001 m of each other (mean RPE(10 m) outdoor-fast 0.0666
#: keep / 0.0669 reject / 0.0665 inflate; indoor-dynamic, shorter than 10 m, RPE(5 m) 0.0313 / 0.0309 / 0.0311),
#: while "reject" leaves 18 % of the outdoor-fast frames unanswered: "inflate" makes the kept frames' Σ cover their
#: error at no end-to-end cost. Test (outdoor-fast 000–003, indoor-dynamic 000–001), keep → inflate: RPE(10 m)
#: outdoor-fast 0.120 → 0.117, indoor-dynamic RPE(5 m) 0.050 → 0.050; kept picked frames ≤2σ x 0.92 → 0.96
#: (benchmarks/RESULTS_refine.md, H15).
KEPT_PRIOR: Literal["keep", "inflate", "reject"] = "inflate"
#: additive σ per axis (x, y, z; m/s, radar frame) of the ``"inflate"`` policy, fitted on the val kept frames above:
#: per axis the smallest σ (0.05 m/s steps) with ≤2σ ≥ 0.95 pooled and ≥ 0.90 in each suite. After: ≤2σ x / y 0.95 /
#: 0.99 pooled, outdoor-fast 0.94 / 1.00, indoor-dynamic 1.00 / 0.95 (≤1σ x 0.74 → 0.84 pooled: one σ cannot put both
#: levels of a two-population error in the band; the tail is what pulls a pose graph). z: kept frames ≤1σ 1.00 already.
#: Fitted (and the numbers above measured) on bad1a53; re-checked after refine's track gate (5fb4e99, which turns 8 of
#: the indoor-dynamic ``prior_disagreement`` frames into answers: 29 kept there): the rule gives (0.45, 0.0, 0.0), the
#: shipped σ gives ≤2σ x / y 0.95 / 1.00 pooled, indoor-dynamic 1.00 / 0.97 (0.93 in y without it); σ_y 0.15 is kept as
#: the value measured end to end.
KEPT_PRIOR_SIGMA_MPS: tuple[float, float, float] = (0.45, 0.15, 0.0)

#: a refined answer that an IMU track (``track.source`` ``imu`` / ``imu-anchored``) disagrees with — the innovation
#: ``y = v − v_track`` has a Mahalanobis² above :data:`TRACK_CONFLICT_CHI2` under ``Σ + P_track``, the track's own
#: fusion gate (:attr:`~unrio.velocity.imu_track.ImuTrackSettings.gate_chi2`) — is emitted with the covariance of the
#: two hypotheses' union, ``Σ + P_track + y yᵀ`` (``info['refine_track_conflict']``, counted ``track_conflict`` in
#: :meth:`NetworkVelocityEstimator.refine_prior_counts`); the answer itself is unchanged. On held-out val indoor-dynamic
#: the refined answers off by > 0.15 m/s (17 of 462, moving people pulling the fit) sat |v − track| 0.27 m/s (median)
#: from the track at σ 0.02–0.05; the good ones 0.016 (H19, benchmarks/RESULTS_refine.md). False → off.
TRACK_CONFLICT_INFLATE = True
#: the same union for the answers whose refinement failed (``r.ok`` False: ``too_few_cells``, ``weak_support``,
#: ``ill_conditioned``, ``prior_disagreement``, …), which emit the network's prior (picked or not): on held-out val5
#: indoor-dynamic-006 a walker passing within a metre of the radar (the ADC at the rail on 5 frames of 1.5 s) gave
#: frames off by 0.3–3.9 m/s at σ 0.02–0.2 with H34's weights (benchmarks/RESULTS_model.md, fifteenth session). Off: its
#: rule (runs/h35/RULE-kept.md) failed, summed val RPE 1.0005× (≤ 1.00× asked), NIS > 25 424 → 414.
TRACK_CONFLICT_KEPT = False
#: the default of the gate; a front end's IMU track uses its own ``settings.gate_chi2``
TRACK_CONFLICT_CHI2 = ImuTrackSettings().gate_chi2
#: the refined read-outs' per-cell at-rest threshold while their IMU track says settled
#: (``RefineSettings.rest_cell_share_still``, :attr:`~unrio.velocity.imu_track.ImuTrack.settled`; a read-out's own
#: :data:`REFINE_SETTINGS` entry wins); None → off. 0.35: just above the largest share of a moving indoor frame on the
#: training stream's val split (0.33). H25b (benchmarks/RESULTS_refine.md) fired it at motion onset; with the onset
#: guard and the linear-acceleration test of ``settled`` (H26c) it fired on no moving frame of 55 val traces and a
#: set made for it (walkers in view of a radar at rest: at-rest frames answered moving 86 → 16 of 967, APE 0.75×),
#: and left the 48 indoor + 7 outdoor-fast val trajectories bit-identical
IMU_STILL_REST_CELL_SHARE: float | None = 0.35


def refine_cov_scale(branch: str, prior: str = "default", radar_preset: str = "default") -> float:
    """``RefineSettings.cov_scale`` of the refined read-out over ``prior`` of ``branch`` on ``radar_preset``: the
    preset's own entry, else the ``"default"`` table's, else 1 (no fit); an aliased read-out (:data:`_COV_SCALE_ALIAS`)
    takes its alias' entry."""
    key = _COV_SCALE_ALIAS.get((branch, prior), (branch, prior))
    own = REFINE_COV_SCALE.get(radar_preset, {})
    return float(own[key] if key in own else REFINE_COV_SCALE["default"].get(key, 1.0))


def emitted_sigma_axis_scale(branch: str, prior: str = "default",
                             radar_preset: str = "default") -> tuple[float, float, float] | None:
    """The :data:`EMITTED_SIGMA_AXIS_SCALE` entry of the refined read-out over ``prior`` of ``branch`` on
    ``radar_preset`` (the preset's own, else the ``"default"`` table's), None when there is none."""
    key = _COV_SCALE_ALIAS.get((branch, prior), (branch, prior))
    own = EMITTED_SIGMA_AXIS_SCALE.get(radar_preset, {})
    f = own.get(key, EMITTED_SIGMA_AXIS_SCALE.get("default", {}).get(key))
    return None if f is None else tuple(float(x) for x in f)


def refine_settings(branch: str, prior: str = "default", radar_preset: str = "default") -> dict[str, object]:
    """The :data:`REFINE_SETTINGS` fields of the refined read-out over ``prior`` of ``branch`` on ``radar_preset``
    (``{}``: the defaults); an aliased read-out (:data:`_COV_SCALE_ALIAS`) takes its alias' entry."""
    key = _COV_SCALE_ALIAS.get((branch, prior), (branch, prior))
    return dict(CELL_DIRECTION_MODEL.get(radar_preset, {})) | dict(REFINE_SETTINGS.get(radar_preset, {}).get(key, {}))


@dataclass(frozen=True)
class Branch:
    """One network branch: its measurement ``source`` name, the model branch its checkpoint is trained for
    (``trained``), the shipped checkpoint stem, the heads it runs and the log-variance that weights its
    Doppler WLS (``weighting``: ``depth`` | ``doppler``; None for velocity-head branches)."""

    name: str
    source: str
    trained: Literal["velocity", "doppler", "grt"]
    weight_stem: str
    heads: tuple[str, ...]
    weighting: Literal["depth", "doppler"] | None = None


#: the one table of network branches
BRANCHES: dict[str, Branch] = {b.name: b for b in (
    Branch("velocity", "unrio-velocity", "velocity", "unrio-velocity", ("velocity", "velocity_unc")),
    Branch("doppler", "unrio-doppler", "doppler", "unrio-doppler", ("dense", "dense_unc"), "depth"),
    Branch("doppler-unc", "unrio-doppler-unc", "doppler", "unrio-doppler", ("dense", "dense_unc"), "doppler"),
    Branch("grt", "grt", "grt", "grt", ("velocity",)),
)}
#: radar preset → shipped weight family
_FAMILY = {"iq1m-indoor": "iq1m", "iq1m-outdoor": "iq1m", "coloradar": "coloradar"}
GRT_COV_MPS2 = 0.01


def set_torch_threads(n: int) -> None:
    """torch's intra-op CPU thread count (per-frame inference uses one unless told otherwise)."""
    torch.set_num_threads(int(n))


def torch_threads() -> int:
    """torch's current intra-op CPU thread count."""
    return int(torch.get_num_threads())


def device_synchronizer(device: str):
    """``torch.cuda.synchronize`` for an available CUDA ``device`` (timers read after it see the queued kernels
    finished), else None (CPU work is synchronous)."""
    if str(device).startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.synchronize
    return None


def branch_spec(branch: str) -> Branch:
    """The :data:`BRANCHES` entry ``branch``; :class:`ConfigError` naming the field otherwise."""
    try:
        return BRANCHES[branch]
    except KeyError:
        raise ConfigError(f"network: field 'branch': expected one of {tuple(BRANCHES)}, found {branch!r}") from None


def weight_file_name(branch: str, radar_name: str) -> str | None:
    """File name of the shipped checkpoint for ``branch`` on ``radar_name`` (None: no family for that radar)."""
    fam = _FAMILY.get(radar_name)
    return f"{branch_spec(branch).weight_stem}-{fam}.safetensors" if fam else None


def default_weights(branch: str, radar_name: str) -> Path:
    """The shipped checkpoint for ``branch`` on radar preset ``radar_name``; :class:`ModelError` if none."""
    name = weight_file_name(branch, radar_name)
    path = weights_dir() / name if name else None
    if path is None or not path.is_file():
        shipped = sorted(p.name for p in weights_dir().glob("*.safetensors"))
        raise ModelError(f"{weights_dir()}: no shipped weights for branch '{branch}' on radar '{radar_name}' "
                         f"(shipped: {shipped}); train one (unrio train) and pass --weights")
    return path


def random_checkpoint(branch: str, radar: RadarConfig, *, model: str = "tiny", seed: int = 0,
                      directory: str | Path | None = None) -> Path:
    """A randomly initialised checkpoint for ``branch`` on ``radar`` (cached per process in a temp folder)."""
    directory = Path(directory or tempfile.gettempdir()) / "unrio-random-weights"
    path = directory / f"{branch}-{radar.name}-{model}-{seed}.safetensors"
    if path.is_file():
        return path
    over = {"encoding": "grt", "uncertainty": False, "doppler_uncertainty": False} if branch == "grt" else {}
    cfg = load_model_config(model, **over)
    torch.manual_seed(seed)
    net = UnrioNet(cfg)
    meta = {"branch": branch_spec(branch).trained, "stage": 3, "random_init": True,
            "radar_presets": {radar.name: {"radar": radar.model_dump(mode="json")}}}
    return save_checkpoint(net, path, meta)


def _conflict_union(v: np.ndarray, cov: np.ndarray, v_track: np.ndarray, cov_track: np.ndarray,
                    chi2: float) -> np.ndarray | None:
    """``Σ + P + y yᵀ`` (``y = v − v_track``) when ``y``'s Mahalanobis² under ``Σ + P`` exceeds ``chi2``, else None
    (:data:`TRACK_CONFLICT_INFLATE`). A singular ``Σ + P`` is not a conflict it can measure: None."""
    y = np.asarray(v, dtype=np.float64) - np.asarray(v_track, dtype=np.float64)
    S = np.asarray(cov, dtype=np.float64) + np.asarray(cov_track, dtype=np.float64)
    try:
        m2 = float(y @ np.linalg.solve(S, y))
    except np.linalg.LinAlgError:
        return None
    if not np.isfinite(m2) or m2 <= chi2:
        return None
    out = S + np.outer(y, y)
    return 0.5 * (out + out.T)


class NetworkVelocityEstimator:
    """Per-frame learned ego-velocity (radar frame, m/s) with covariance. Stateless across frames."""

    def __init__(self, branch: str = "velocity", weights: str | Path | None = None,
                 radar_cfg: RadarConfig | None = None, device: str = "cpu", dtype: str = "fp32",
                 wls_ridge: float = 1e-6):
        self.spec = branch_spec(branch)
        if dtype not in ("fp32", "bf16"):
            raise ConfigError(f"NetworkVelocityEstimator: field 'dtype': expected 'fp32' or 'bf16', found {dtype!r}")
        self.branch, self.name, self.dtype, self.wls_ridge = branch, self.spec.source, dtype, wls_ridge
        self.device = torch.device(device)
        if weights is None:
            radar_name = radar_cfg.name if radar_cfg is not None else "iq1m-indoor"
            weights = default_weights(branch, radar_name)
        self.weights = Path(weights)
        meta = read_metadata(self.weights)
        presets = meta.get("radar_presets") or {}
        if radar_cfg is None:
            if not presets:
                raise ModelError(f"{self.weights}: field 'radar_presets': checkpoint names no radar; pass radar_cfg")
            radar_cfg = RadarConfig(**next(iter(presets.values()))["radar"]) if "radar" in next(
                iter(presets.values())) else preset(next(iter(presets)))
        self.radar = radar_cfg
        self.model, self.meta = load_checkpoint(self.weights, self.device)
        self._check(meta, presets)
        self.geometry = self.model.cfg.geometry(radar_cfg)
        self.frontend = TorchSpectrum(radar_cfg, self.model.cfg.spectrum_config(radar_cfg)).to(self.device)
        self.dirs, self.visible = directions(self.model.cfg.output_grid)
        cal = self.meta.get("calibration") or {}
        scales = cal.get("wls_scale") or {}
        self.cov_scale = float(scales.get(self.spec.weighting or "depth", 1.0))
        self.unc_scale = float(scales.get("doppler", 1.0))
        self._uniform_cov: np.ndarray | None = None
        self._refiners: dict[str, SpectralRefiner] = {}

    def refiner(self, prior: str = "default") -> SpectralRefiner:
        """The :class:`~unrio.velocity.refine.SpectralRefiner` of the refined read-out over ``prior``."""
        if prior not in self._refiners:
            own = {"rest_cell_share_still": IMU_STILL_REST_CELL_SHARE,
                   **refine_settings(self.branch, prior, self.radar.name)}
            st = RefineSettings(cov_scale=refine_cov_scale(self.branch, prior, self.radar.name), **own)
            self._refiners[prior] = SpectralRefiner(self.radar, self.frontend.out_shape, st,
                                                    tdm_compensated=self.frontend.spec.tdm_compensation)
        return self._refiners[prior]

    def refine_counts(self) -> dict[str, dict[str, int]]:
        """Per prior read-out: how many frames were refined and why the others kept the prior."""
        return {k: dict(r.counts) for k, r in self._refiners.items()}

    def refine_prior_counts(self) -> dict[str, dict[str, int]]:
        """Per prior read-out: which start won the refinement (``network`` / ``track`` / ``between``)."""
        return {k: dict(r.prior_counts) for k, r in self._refiners.items()}

    def _check(self, meta: dict, presets: dict) -> None:
        cfg = self.model.cfg
        is_grt = cfg.encoding == "grt" and not cfg.uncertainty
        if (self.branch == "grt") != is_grt:
            raise ModelError(f"{self.weights}: field 'branch': expected a {'GRT' if self.branch == 'grt' else 'UNRIO'} "
                             f"checkpoint for branch '{self.branch}', found encoding={cfg.encoding}, "
                             f"uncertainty={cfg.uncertainty}")
        trained = meta.get("branch")
        need = self.spec.trained
        if trained is not None and trained != need:
            raise ModelError(f"{self.weights}: field 'branch': expected a checkpoint trained for '{need}', found "
                             f"'{trained}'")
        if self.branch == "doppler-unc" and not cfg.doppler_uncertainty:
            raise ModelError(f"{self.weights}: field 'model.doppler_uncertainty': expected True for branch "
                             f"'doppler-unc', found False")
        if self.branch != "grt" and meta.get("stage", 3) < 3:
            log.warning("%s: stage-%s checkpoint: its uncertainty is untrained",
                                                        self.weights, meta.get("stage"))
        if presets and self.radar.name not in presets:
            raise ModelError(f"{self.weights}: field 'radar_presets': expected the trace's radar "
                             f"'{self.radar.name}' among the presets it was trained on, found {sorted(presets)}; "
                             f"fine-tune it (unrio train --init) or pass --weights for this radar")
        if presets and self.radar.name in presets and "radar" in presets[self.radar.name]:
            trained_radar = RadarConfig(**presets[self.radar.name]["radar"])
            if trained_radar.iq_shape != self.radar.iq_shape or not np.isclose(
                    trained_radar.max_velocity_mps, self.radar.max_velocity_mps, rtol=1e-3):
                raise ModelError(f"{self.weights}: field 'radar_presets.{self.radar.name}': expected the waveform it "
                                 f"was trained on (IQ {trained_radar.iq_shape}, v_max "
                                 f"{trained_radar.max_velocity_mps:.3f} m/s), found IQ {self.radar.iq_shape}, v_max "
                                 f"{self.radar.max_velocity_mps:.3f} m/s")

    # ---- batched inference ---------------------------------------------------------------------------
    def spectrum(self, iq_batch) -> torch.Tensor:
        """IQ ``(B, chirp, tx, rx, sample)`` complex → model input ``(B, D, E, A, R, 2)`` float32."""
        with torch.no_grad():
            cube = self.frontend(iq_batch)
            return torch.view_as_real(cube)

    def infer(self, iq_batch) -> dict[str, np.ndarray]:
        """The network pass, no read-out. Returns numpy arrays in SI units: velocity branches
        ``velocity_mps (B, 3)`` (and ``velocity_logvar (B, 3)`` ln m²/s²); Doppler branches ``depth_m``,
        ``doppler_mps``, ``depth_logvar`` and, if the model has it, ``doppler_logvar`` ``(B, O_E, O_A)``; every
        branch also ``cube (B, D, E, A, R)`` complex64, the spectrum the refined read-outs work on, and ``dc
        (B, tx, rx, R)`` complex64, the range FFT of the chirp sum (what DC removal took out: the at-rest test)."""
        g = self.geometry
        x = self.spectrum(iq_batch)
        cube = torch.view_as_complex(x)
        with torch.no_grad(), torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.dtype == "bf16"):
            o = self.model({"spectrum": x}, heads=self.spec.heads)
        o = {k: v.float().cpu() for k, v in o.items()}
        # the spectrum and the zero-Doppler content DC removal took out (range FFT of the chirp sum), for the
        # refined read-outs
        iq_np = iq_batch.cpu().numpy() if isinstance(iq_batch, torch.Tensor) else np.asarray(iq_batch)
        iq_np = iq_np if iq_np.ndim == 5 else iq_np[None]
        dc = np.fft.fft(iq_np.sum(axis=1), axis=-1)[..., : self.frontend.n_range].astype(np.complex64)
        res: dict[str, np.ndarray] = {"cube": cube.cpu().numpy(), "dc": dc}
        if self.spec.weighting is None:
            res["velocity_mps"] = (o["velocity"] * g.v_max_mps).double().numpy()
            if "velocity_logvar" in o and self.branch != "grt":
                res["velocity_logvar"] = (o["velocity_logvar"] + g.log_velocity_scale).double().numpy()
            return res
        res["depth_m"] = (o["depth"] * g.depth_max_m).numpy()
        res["doppler_mps"] = (o["doppler"] * g.v_max_mps).double().numpy()
        res["depth_logvar"] = (o["depth_logvar"] + g.log_depth_scale).double().numpy()
        if "doppler_logvar" in o:
            res["doppler_logvar"] = (o["doppler_logvar"] + g.log_velocity_scale).double().numpy()
        return res

    def readouts(self) -> tuple[Readout, ...]:
        """The read-outs this estimator offers (``default`` always; ``uniform``/``unc`` on Doppler branches;
        ``refined`` (and ``unc-refined``) on UNRIO branches: the spectral refinement over that prior)."""
        if self.branch == "grt":
            return ("default",)
        if self.spec.weighting is None:
            return ("default", "refined")
        if self.model.cfg.doppler_uncertainty:
            return ("default", "uniform", "unc", "refined", "unc-refined")
        return ("default", "uniform", "refined")

    def readout(self, out: dict[str, np.ndarray], kind: Readout = "default") -> tuple[np.ndarray, np.ndarray]:
        """Velocity ``(B, 3)`` m/s and covariance ``(B, 3, 3)`` (m/s)² from :meth:`infer` outputs.

        Raises :class:`EstimationError` when the WLS is ill-posed and :class:`ConfigError` for a read-out
        this branch does not offer.
        """
        if kind not in self.readouts():
            raise ConfigError(f"{self.weights}: field 'readout': expected one of {self.readouts()} for branch "
                              f"'{self.branch}', found {kind!r}")
        if kind in ("refined", "unc-refined"):  # before the velocity-head return: every UNRIO branch refines
            prior = "default" if kind == "refined" else "unc"
            v0, c0 = self.readout(out, prior)
            ref = self.refiner(prior)
            res = [ref.refine(out["cube"][b], v0[b], c0[b], out["dc"][b]) for b in range(v0.shape[0])]
            return np.stack([r.v for r in res]), np.stack([r.cov for r in res])
        if self.spec.weighting is None:
            v = out["velocity_mps"]
            if self.branch == "grt":
                return v, np.broadcast_to(np.eye(3) * GRT_COV_MPS2, v.shape[:-1] + (3, 3)).copy()
            return v, np.exp(out["velocity_logvar"])[..., None] * np.eye(3)
        dop, dirs, vis = out["doppler_mps"], self.dirs.double().numpy(), self.visible.numpy()
        if kind == "uniform":
            v, _ = wls_velocity(dop, np.zeros_like(dop), dirs, vis)
            if self._uniform_cov is None:
                self._uniform_cov = uniform_covariance(dirs, vis)
            return v, np.broadcast_to(self._uniform_cov, v.shape[:-1] + (3, 3)).copy()
        if kind == "unc":
            lv, scale = out["doppler_logvar"], self.unc_scale
        else:
            lv, scale = out[f"{self.spec.weighting}_logvar"], self.cov_scale
        v, cov = wls_velocity(dop, lv, dirs, vis, scale=scale, ridge=self.wls_ridge)
        return v, 0.5 * (cov + np.swapaxes(cov, -1, -2))

    def predict(self, iq_batch) -> dict[str, np.ndarray]:
        """:meth:`infer` plus the ``default`` read-out as ``v_radar (B, 3)`` m/s and ``cov (B, 3, 3)`` m²/s²."""
        res = self.infer(iq_batch)
        res["v_radar"], res["cov"] = self.readout(res, "default")
        return res

    def measurement(self, t_s: float, out: dict[str, np.ndarray], index: int = 0,
                    kind: Readout = "default", track: PriorTrack | ImuTrack | None = None,
                    trace_key: object = None, imu: ImuSamples | None = None,
                    fallback: PriorTrack | None = None, row_offset_scale: float = 1.0) -> Measurement:
        """Row ``index`` of :meth:`infer` outputs as a measurement (or the reason there is none).

        Refined read-outs with a ``track`` (:class:`~unrio.velocity.refine.PriorTrack` or
        :class:`~unrio.velocity.imu_track.ImuTrack`, one per front end and trace ``trace_key``; ``imu``: the IMU
        samples since the last frame, for the IMU track): the tracked prior competes with the network prior for
        the ambiguity interval (an IMU track anchored at rest picks it), and an accepted answer updates the track;
        ``info['refine_prior']`` says which start won, ``info['refine_picked']`` whether an IMU track picked.
        ``fallback``: the last-answer track fed beside an IMU track and used while it has no state (a dropout, after
        a reset; counted in the IMU track's ``last_answer_prior``). ``row_offset_scale``: the refiner's
        row-offset σ_b factor (:meth:`~unrio.velocity.pitch_calib.PitchCalibration.row_offset_scale`)."""
        base = {"refined": "default", "unc-refined": "unc"}.get(kind, kind)
        source = self.name if base == "default" else (f"{self.name}:uniform" if base == "uniform"
                                                      else "unrio-doppler-unc")
        row = {k: a[index:index + 1] for k, a in out.items()}
        info: dict = {"weights": str(self.weights)}
        try:
            v, cov = self.readout(row, base)
        except EstimationError as exc:
            return Rejection(float(t_s), f"{'uniform_wls' if kind == 'uniform' else 'wls'}: {exc}", source)
        if base != kind:  # refined read-out: the prior above, refined against the spectrum (or kept, counted)
            tp = track.prior(t_s, trace_key, imu=imu) if track is not None else None
            src = track.source if track is not None else "last"
            fp = fallback.prior(t_s, trace_key) if fallback is not None else None
            if tp is None and fp is not None:
                tp, src = fp, fallback.source
                track.counts["last_answer_prior"] += 1
            still = isinstance(track, ImuTrack) and track.settled
            r = self.refiner(base).refine(row["cube"][0], v[0], cov[0], row["dc"][0], track=tp, track_source=src,
                                          row_offset_scale=row_offset_scale, imu_still=still)
            if r.ok:
                for tk in (track, fallback):
                    if tk is not None:
                        tk.accept(t_s, r.v, r.cov, trace_key, at_rest=r.reason == "at_rest")
            v, cov = r.v[None], r.cov[None]
            imu_tp = tp is not None and src in ("imu", "imu-anchored")
            if TRACK_CONFLICT_INFLATE and r.ok and r.reason == "refined" and imu_tp:
                cov = self._grown_on_conflict(base, v, cov, tp, track, info, "track_conflict")
            f = emitted_sigma_axis_scale(self.branch, base, self.radar.name)
            if f is not None:
                d = np.asarray(f, dtype=np.float64)
                cov = cov * d[None, :, None] * d[None, None, :]
                info["emitted_sigma_axis_scale"] = f
            source = f"{source}:refined"
            info.update(refine=r.reason, refine_cells=r.n_cells, refine_prior=r.prior,
                        refine_tracked=tp is not None, refine_picked=r.picked)
            if not r.ok and r.picked and KEPT_PRIOR != "keep":   # the kept prior of a picked interval
                if KEPT_PRIOR == "reject":
                    return Rejection(float(t_s), f"refine_kept:{r.reason}", source)
                if KEPT_PRIOR != "inflate":
                    raise ConfigError(f"unrio.velocity.network: field 'KEPT_PRIOR': expected 'keep', 'inflate' or "
                                      f"'reject', found {KEPT_PRIOR!r}")
                cov = cov + np.diag(np.square(np.asarray(KEPT_PRIOR_SIGMA_MPS, dtype=np.float64)))[None]
                info["refine_kept_sigma_mps"] = tuple(float(s) for s in KEPT_PRIOR_SIGMA_MPS)
            if TRACK_CONFLICT_KEPT and not r.ok and imu_tp:
                cov = self._grown_on_conflict(base, v, cov, tp, track, info, "kept_conflict")
        m = VelocityMeasurement(float(t_s), v[0], cov[0], source, info)
        if not m.is_valid():
            return Rejection(float(t_s), "non-finite or non-PD network output", source)
        return m

    def _grown_on_conflict(self, base: str, v: np.ndarray, cov: np.ndarray, tp: tuple, track: object, info: dict,
                           counter: str) -> np.ndarray:
        """``cov (1, 3, 3)`` grown to the union with the IMU track's prior ``tp`` when they conflict under the gate of
        the track in use (its settings may not be the defaults; :func:`_conflict_union`), marked in ``info`` and
        counted ``counter`` in :meth:`refine_prior_counts`; else ``cov`` unchanged."""
        chi2 = getattr(getattr(track, "settings", None), "gate_chi2", TRACK_CONFLICT_CHI2)
        grown = _conflict_union(v[0], cov[0], tp[0], tp[1], chi2)
        if grown is None:
            return cov
        info["refine_track_conflict"] = True
        self.refiner(base).prior_counts[counter] += 1
        return grown[None]

    def __call__(self, t_s: float, iq: np.ndarray) -> Measurement:
        """One IQ frame ``(chirp, tx, rx, sample)`` → the ``default`` read-out."""
        return self.measurement(t_s, self.infer(np.asarray(iq)[None]))


class NetworkFrontEnd:
    """The :class:`~unrio.velocity.measurement.FrontEnd` of one read-out of a :class:`NetworkVelocityEstimator`.

    Front ends built over the same estimator share its network pass: the first one to see a frame runs
    :meth:`NetworkVelocityEstimator.infer` (cached on the frame), the others only solve their read-out.
    """

    def __init__(self, estimator: NetworkVelocityEstimator, readout: Readout = "default",
                 imu_track: bool | ImuTrackSettings | None = None, imu_preset: str = "mti3",
                 pitch_calib: bool | None = None) -> None:
        if readout not in estimator.readouts():
            raise ConfigError(f"{estimator.weights}: field 'readout': expected one of {estimator.readouts()} for "
                              f"branch '{estimator.branch}', found {readout!r}")
        self.estimator = estimator
        self.readout: Readout = readout
        self.name = f"net:{estimator.branch}" + ("" if readout == "default" else f":{readout}")
        refined = readout in ("refined", "unc-refined")
        #: the tracked prior of the refined read-outs: this front end's own, keyed by the frame's trace (a new
        #: trace, time going backwards or a stale track resets it; an estimator shared across traces never
        #: carries one trace's track into the next)
        self.track = PriorTrack() if refined else None
        #: the IMU-propagated track (:class:`~unrio.velocity.imu_track.ImuTrack`) used instead on traces with an IMU
        #: (``imu_track``: None → :data:`IMU_TRACK`; settings → on with them); ``imu_preset``: the trace's IMU noise
        self.imu_preset = imu_preset
        use = IMU_TRACK if imu_track is None else imu_track
        self.imu_track = (ImuTrack(imu_preset=imu_preset, settings=use if isinstance(use, ImuTrackSettings) else None)
                          if refined and use else None)
        self._trace_imu: dict[object, bool] = {}
        on = pitch_calib_default(estimator.radar.name) if pitch_calib is None else pitch_calib
        #: the per-trace pitch calibration of the answers against the IMU (only beside the IMU track; ``pitch_calib``
        #: None → :func:`pitch_calib_default` of the radar preset, the run config's ``frontends.network.pitch_calib``)
        self.pitch_calib = PitchCalibration(imu_preset=imu_preset) if self.imu_track is not None and on else None

    def _track_for(self, frame: Frame, key: object) -> PriorTrack | ImuTrack | None:
        """The IMU track on a trace with an IMU (bound to its extrinsic when the trace changes), else the last-answer
        track."""
        if self.imu_track is None:
            return self.track
        if key not in self._trace_imu:
            try:
                has = len(frame.trace.imu()) > 1
            except Exception as exc:  # noqa: BLE001 - a trace without a (readable) IMU: the last-answer track
                log.info("%s: no readable IMU (%s: %s): the refined read-out uses the last-answer track",
                         getattr(frame.trace, "path", "trace"), type(exc).__name__, exc)
                self.imu_track.counts["no_trace_imu"] += 1
                has = False
            self._trace_imu = {key: has}
            if has:
                self.imu_track.bind(frame.trace.T_body_radar, self.imu_preset)
                if self.pitch_calib is not None:
                    self.pitch_calib.bind(frame.trace.T_body_radar, self.imu_preset)
        return self.imu_track if self._trace_imu[key] else self.track

    @staticmethod
    def _key(frame: Frame) -> tuple:
        return (id(frame.trace), str(getattr(frame.trace, "path", "")))

    def feed(self, frame: Frame) -> None:
        """Hand the frame's IMU interval to the IMU track (once per frame), before anything can refuse the frame:
        the input gate (:class:`ImuFirst`) or a WLS error, so no interval is lost (H11 finding 2)."""
        if self.track is None:
            return
        key = self._key(frame)
        if self._track_for(frame, key) is self.imu_track:
            frame.memo(("imu_feed", id(self)), lambda: self._feed_imu(frame, key))

    def _feed_imu(self, frame: Frame, key: object) -> None:
        self.imu_track.feed(frame.t_s, key, frame.bundle.imu)
        if self.pitch_calib is not None:
            self.pitch_calib.feed(frame.t_s, key, frame.bundle.imu)

    def __call__(self, frame: Frame) -> Measurement:
        self.feed(frame)
        est = self.estimator
        out = frame.memo(("network", id(est)), lambda: est.infer(np.asarray(frame.iq())[None]))
        key = self._key(frame)
        track = self._track_for(frame, key) if self.track is not None else None
        # the last-answer track is fed beside the IMU track and used while that has no state (H11 finding 6)
        fallback = self.track if track is self.imu_track and track is not None else None
        calib = self.pitch_calib is not None and track is self.imu_track
        rs = self.pitch_calib.row_offset_scale(key) if calib and PITCH_CALIB_ROWS else 1.0
        m = est.measurement(frame.t_s, out, 0, self.readout, track, key, fallback=fallback, row_offset_scale=rs)
        if calib and isinstance(m, VelocityMeasurement):
            # downstream of the refiner and the track: the answer pitched back by the trace's fit so far
            m = self.pitch_calib.correct(key, m)
        return m

    def describe(self) -> dict:
        est = self.estimator
        return {"name": self.name, "branch": est.branch, "readout": self.readout, "weights": str(est.weights),
                "dtype": est.dtype, "cov_scale": est.cov_scale, "refine": est.refine_counts(),
                "refine_prior": est.refine_prior_counts(),
                "track": dict(self.track.counts) if self.track is not None else None,
                "imu_track": dict(self.imu_track.counts) if self.imu_track is not None else None,
                "pitch_calib": dict(self.pitch_calib.counts) if self.pitch_calib is not None else None,
                "model": est.model.cfg.model_dump(mode="json"),
                "checkpoint": {k: est.meta.get(k) for k in ("branch", "stage", "git_revision", "calibration")}}


class ImuFirst:
    """A front end ``inner`` (the input gate around ``network``) that first feeds ``network``'s IMU track the frame's
    IMU, so a frame the gate refuses still hands its IMU interval on (H11 finding 2). Name and settings are
    ``inner``'s."""

    def __init__(self, inner: FrontEnd, network: NetworkFrontEnd) -> None:
        self.inner, self.network = inner, network
        self.name = inner.name

    def __call__(self, frame: Frame) -> Measurement:
        self.network.feed(frame)
        return self.inner(frame)

    def describe(self) -> dict:
        return self.inner.describe()
