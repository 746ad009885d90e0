"""Dense-spectrum refinement of a prior ego-velocity with the static-world Doppler relation (issue #12).

:class:`SpectralRefiner` takes one frame's spectrum cube ``(D, E, A, R)`` — what the network front end
already computes (:class:`unrio.radar.spectrum_torch.TorchSpectrum`: DC-removed, TDM-compensated with the
measured, wrapped Doppler) — and a prior velocity ``v0`` (m/s, radar frame FLU) with covariance ``Σ0``; it
returns a refined velocity and covariance, or the prior unchanged with the reason (the consistency gate).
No detection list: every (azimuth bin, range bin) cell of the cube is a candidate, weighted by its power.

Conventions (DESIGN.md): a static scatterer in direction ``u`` has radial velocity ``d = −v·u``, positive =
range increasing; Doppler bin ``k`` (fftshifted) ↔ ``(k − N/2)·Δv``. Steps:

1. **Virtual array.** The cube's angle DFT is inverted at the ``G`` occupied grid cells (one matrix, exact for
   any zero padding) → ``x (D, G, R)``, range bins below ``min_range_bin`` left out. With ``doppler_window``
   a Hann window is applied along slow time as the exact 3-tap kernel on the Doppler axis (the neighbours
   re-phased to each bin's TDM compensation): without it, the leakage of strong near-zero-Doppler returns
   forms a ridge a few bins from DC that attracts velocity hypotheses.
2. **Beams** on a fine azimuth grid (``fine_azimuth`` bins uniform in sine, elevation steering 0):
   ``y = a_nᵀ x``, the steering times the TDM re-compensation ``exp(−2πj·n·slot/N_tx)`` of Doppler wrap
   ``n``. The front end compensated each TX slot with the wrapped bin ``k``; the unwrapped bin
   ``q = k + n·N`` needs the extra slot phase of the wrap (aliased frames: without it the TX mis-align).
3. **Cells around a hypothesis v.** Per (azimuth, range) cell, the predicted unwrapped Doppler
   ``q0 = −u·v / Δv`` (the prior picks the ambiguity interval) and the power peak within
   ``±clip(⌈k_σ·σ_d/Δv⌉, h_min, h_max)`` bins (``σ_d² = max_u uᵀΣ0u``). A cell counts when the peak is
   interior, more than ``dc_guard_bins`` from the DC-removed zero-Doppler bin, ``SNR ≥ min_snr_db`` over the
   bin's median power, and a local maximum in azimuth and range at that Doppler bin (one cell per
   scatterer). Log-parabolic sub-bin offsets in Doppler and azimuth; the elevation sine by monopulse
   between the two rows' shared columns, less a known row-phase calibration ``elevation_offset_sine``.
4. **Robust WLS** over the cells: weights ``SNR^weight_power`` × ``(σ_d/σ_i)²`` × Cauchy IRLS on the
   standardised residuals (scale from their median absolute value), solved by the one numpy WLS core
   :func:`unrio.geometry.wls_velocity`. ``σ_i`` is the cell's residual σ (:meth:`SpectralRefiner.cell_scale`):
   the Doppler term ``σ_d`` plus the measured direction's errors mapped through ``∂(u·v)/∂(u_y, u_z)`` — at
   speed the monopulse elevation of mixed-elevation cells dominates (val outdoor-fast at ≥ 4.5 m/s: 29–40 % of
   the cells within 0.03 m/s at the TRUE velocity, 46–60 % within their own tolerance ``inlier_mps·σ_i/σ_d``,
   capped at ``max_inlier_bins`` Doppler bins). Every "within ``inlier_mps``" below is that per-cell tolerance.
   Off by default (``σ_uy = σ_uz = 0``: ``σ_i = σ_d``, the shipped answers), see the settings.
5. **Start.** The prior's own cells (window ±(h_min + 1)) are solved first. Unless they are clearly consistent
   (``accept_fraction`` of them within ``inlier_mps``), a coarse-to-fine grid search over ``(v_x, v_y)``
   within ±``search_sigmas``·σ of the prior (≤ ``max_search_mps``) proposes ``search_candidates`` maxima of
   the static-world score ``Σ_j log(1 + SNR_j)`` of the range-summed power (``aᴴ C_k a``,
   ``C_k = Σ_r x xᴴ``) on the predicted Doppler curve. Each is solved like the prior, and the one whose
   cells within ``inlier_mps`` carry the most weight starts the ``passes`` (3–4 with ±h_min windows). The
   search keeps the passes out of local minima when the prior is off by more than a few bins. In forward motion even
   the truth's cells are never that consistent (val: median share 0.58 forward, 0.43 outdoor-fast), so with an
   interval an anchored IMU track picked, its two starts agreeing (``start_agree_mps``) also skip the search. Judging the
   candidates by per-cell inliers keeps them off constant-Doppler ridges that the range-summed score alone
   likes. With ``support_range_window`` the starts' and candidates' cells come from range-windowed power (Hann
   in fast time, the 3-tap kernel on the range bins): the front end's range FFT is unwindowed, and a strong near
   mover's range sidelobes otherwise form a streak of cells at its azimuth and Doppler over every range bin, which
   fits any hypothesis through that azimuth and out-supports the static world. ``support_power`` ≠ 1 sums
   (inlier weight)^p over azimuth beams instead of the raw weight (measured, off).
6. **Covariance** ``cov_scale · σ̂² (DᵀWD)⁻¹ + σ_floor² I + σ_b² J Jᵀ + σ_baz² J_az J_azᵀ``, ``σ̂² = Σ w r² /
   (N − 3)`` (weights normalised to mean 1). ``cov_scale`` is fitted on validation scenes per read-out and radar
   preset (:func:`unrio.velocity.network.refine_cov_scale`).
   The ``σ_b`` term is the unknown phase offset between the two rows (the channels' residual phase errors): it
   shifts every monopulse sine by one ``b`` and pitches the answer by ``J·b ≈ (0, 0, v_x·⟨1/u_x⟩)·b``, which
   no number of cells averages out — the forward ``v_z`` bias of the refined read-out (held-out indoor-forward:
   the trace's simulated offset predicts the sign and size of its ``v_z`` bias, 2026-12-20). The ``σ_baz`` term is
   the same errors' linear phase slope across the azimuth columns: one offset ``b_az`` of every azimuth sine, a yaw
   of the answer by ``J_az·b_az ≈ (−v_y, 1.4·v_x, 0)·b_az`` (held-out forward and outdoor-fast: the traces' simulated
   ``b_az`` predicts their mean ``v_y`` error, e.g. test forward-000 −0.020 predicted, −0.019 measured; RESULTS_refine.md
   2026-12-20 H7).
7. **At rest** (given ``dc``, the zero-Doppler content DC removal took out): zero-Doppler energy above
   ``rest_ratio`` × the other bins' → ``v = 0`` with σ ``rest_sigma_mps`` (reason ``at_rest``). A large mover
   in front of a radar at rest defeats this energy test (a walker within a few metres carries more energy, through
   its micro-Doppler and its range and azimuth sidelobes, than the whole static world's zero Doppler), so a second,
   per-cell test also answers at rest (:meth:`SpectralRefiner.rest_cell_share`): the share of the occupied
   (fine azimuth, range) beam cells whose zero-Doppler power is at least their strongest other Doppler bin's,
   at or above ``rest_cell_share``. A mover takes the cells it dominates; the static world keeps the rest. The
   share is taken range-windowed (Hann, as the 3-tap kernel on the range bins of both): unwindowed, the range
   sidelobes of what is fixed to the radar (the TX→RX coupling tone) put zero-Doppler power into every range bin
   of every frame, and moving frames reached 0.88 (indoor) to 0.98 (outdoor).
8. **Gate.** The prior is kept, and the reason counted (:attr:`SpectralRefiner.counts`), for:
   - fewer than ``min_cells`` cells (``too_few_cells``);
   - weak support (``weak_support``): fewer than ``min_cells`` inliers, an inlier share below
     ``min_inlier_fraction``, or inliers spanning less than ``min_azimuth_spread`` in ``u_y``;
   - an ill-conditioned system (``max_condition``), or a non-finite result;
   - a result whose Mahalanobis² to ``v0`` under ``Σ0 + Σ`` exceeds ``gate_chi2`` (``prior_disagreement``).
9. With ``fuse_prior``, the answer is the product of the refined and the prior Gaussians (the spectrum barely
   sees ``v_z`` of a planar scene; the refined σ_z is floored at ``z_sigma_floor_mps`` first, so the prior
   keeps it). ``fuse_prior_axes`` narrows the prior's part to its marginal on those axes (a prior whose σ on the
   others is not to be trusted: ColoRadar's velocity head in ``v_y``, :data:`unrio.velocity.network.REFINE_SETTINGS`).
10. **Tracked prior** (:class:`PriorTrack`, optional ``track`` of :meth:`SpectralRefiner.refine`): velocity is
   continuous, so the last accepted answer, its covariance grown by ``(a_max·Δt)²``, is a second prior. When
   it lies in another ambiguity interval than the network prior, it (and the intervals between) compete with
   the network prior as starts on inlier support (one batched :meth:`SpectralRefiner.cells_many` pass); the
   winner (``RefineResult.prior``, counted in ``prior_counts``) is the prior of the search, the gate, the
   fusion and of a kept frame. This resolves aliased Doppler the network puts in the wrong interval.
11. **Interval test** (:meth:`SpectralRefiner.intervals`, per frame, no track needed): the network prior shifted
   by whole intervals ``m·2v_max`` along the boresight and along its own direction — those its σ does not rule
   out, up to the preset's plausible top speed (:data:`TOP_SPEED_VMAX`) — are starts in the same batched pass.
   Off-boresight cells tell them apart (``2v_max·m·u·e`` is a whole number of intervals only at ``u·e = 1``), and
   a wrong wrap mis-aligns the TX slots (:meth:`_steering`). A winning interval (``prior = "interval"``) is the
   prior of the gate and the fusion; a frame the gate rejects keeps the network prior. Off by default
   (``interval_top_speed_vmax = 0``; ``None`` takes the preset's top speed).
12. **IMU track** (:class:`unrio.velocity.imu_track.ImuTrack`, ``track_source``): the IMU-propagated velocity of the
   trace as the tracked prior. Anchored by an at-rest answer and certain along the boresight (``σ_x <
   track_pick_sigma_vmax``·v_max), it picks the interval: the network prior moved into it is the prior of the gate
   and the fusion (``prior = "imu"``), the track's own prediction one more start; the unmoved network prior wins only
   as the faster hypothesis with ``track_challenge_ratio`` × the moved prior's support; clearly moving, it overrules
   the at-rest tests (whole intervals look at rest). Unanchored it competes as in step 10, a winning track start
   handing the gate the network prior moved into its interval: the IMU never enters the answer.

Cost: the at-rest test runs first (a frame at rest costs the virtual array only); the starts and the search
candidates are each one vectorised ``cells_many`` pass over all hypotheses' azimuth rows; the IRLS
iterations solve the 3×3 normal equations inline, the last one through :func:`unrio.geometry.wls_velocity`.

Pure numpy. The cost per Doppler wrap in use is ``D·J·G·R`` complex multiply-adds for the beams (``J`` fine
azimuth bins inside ±``max_azimuth_sine``), plus one ``cells`` pass per candidate and pass.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

from unrio.errors import ConfigError, EstimationError
from unrio.geometry import wls_velocity
from unrio.radar.config import RadarConfig
from unrio.radar.spectrum import tdm_phase

#: Cauchy IRLS tuning constant (95 % efficiency at the Gaussian)
CAUCHY_C = 2.385

#: plausible top speed per radar preset (× its v_max), the reach of the interval hypotheses: the training stream
#: draws indoor rides to 1.5 v_max and outdoor rides to 3.5 v_max (configs/train/stream.yaml); held-out val
#: outdoor-fast reaches 4.3 v_max (7.7 m/s), so outdoor gets 5; indoor 2 (val indoor-dynamic with 5·v_max: y RMSE
#: 0.36 / 0.32 → 0.49 / 0.52 m/s on val-000 / 001, no frame there is that fast). Not listed: DEFAULT_TOP_SPEED_VMAX
TOP_SPEED_VMAX = {"iq1m-indoor": 2.0, "iq1m-bike": 2.0, "iq1m-outdoor": 5.0}
DEFAULT_TOP_SPEED_VMAX = 5.0


def _median_rows(a: np.ndarray) -> np.ndarray:
    """``np.median(a, axis=1)`` of a 2-D array through one partition, without np.median's per-call overhead (same
    values and dtype)."""
    n = a.shape[1]
    h = n // 2
    if n % 2:
        return np.partition(a, h, axis=1)[:, h]
    p = np.partition(a, (h - 1, h), axis=1)
    return (p[:, h - 1] + p[:, h]) / 2


def _median(a: np.ndarray) -> float:
    """``np.median`` of a 1-D array (:func:`_median_rows` of its one row)."""
    return float(_median_rows(a[None])[0])


def _range_hann(a: np.ndarray, edges: bool = False) -> np.ndarray:
    """Hann in fast time = the 3-tap kernel ``0.5·a[r] − 0.25·(a[r−1] + a[r+1])`` on the range bins (last axis):
    the interior bins ``1 … R−2``, or with ``edges`` all ``R`` (the missing neighbour at either end left out)."""
    if edges:
        out = 0.5 * a
        out[..., 1:] -= 0.25 * a[..., :-1]
        out[..., :-1] -= 0.25 * a[..., 1:]
        return out
    t = np.add(a[..., :-2], a[..., 2:])
    t *= 0.25
    out = np.multiply(a[..., 1:-1], 0.5)
    out -= t
    return out


@dataclass(frozen=True)
class RefineSettings:
    """Settings of :class:`SpectralRefiner` (defaults measured on validation scenes, benchmarks/RESULTS_refine.md)."""

    fine_azimuth: int = 32                    #: A_f: zero-padded azimuth DFT size the cells live on
    max_azimuth_sine: float = 0.87            #: cells with |u_y| above (≈ 60°) are left out
    max_elevation_sine: float = 0.7           #: monopulse elevation sines clipped here
    elevation_offset_sine: float = 0.0        #: known monopulse sine offset (the rows' phase calibration), taken off
    #: the cells' boresight component from their monopulse elevation sine ``m``: ``u_x = √(1 − u_y² − (k·m)² − s²)``
    #: (:meth:`SpectralRefiner.cell_directions`: in the final passes only), the conditional mean of ``u_x`` given ``m``. A cell mixes scatterers at
    #: several elevations (floor and ceiling at one range and azimuth); its one Doppler peak is their power-weighted
    #: ``v·u``, its monopulse sine their centroid, so ``u_x`` from the centroid alone is too long by the spread ``s²/2``
    #: and the answer's speed too low; and ``|m|`` scatters wider than the centroids (``k`` < 1: the shrinkage to the
    #: mean). The ``v_z`` column keeps ``m``. Defaults (k = 1, s = 0): off. Per radar preset
    #: (``network.CELL_DIRECTION_MODEL``), measured on val cells at the true velocity (benchmarks/RESULTS_refine.md H23).
    elevation_shrink: float = 1.0             #: k (1 = none)
    elevation_spread_sine: float = 0.0        #: s (0 = none)
    min_range_bin: int = 3                    #: range bins below are left out (TX→RX leakage, near field)
    range_peaks: bool = True                  #: keep only cells that are local maxima in range too
    window_sigmas: float = 3.0                #: k_σ: half window = k_σ · σ_d of the prior (in Doppler bins)
    min_half_window: int = 2                  #: h_min bins (also the second pass's window)
    max_half_window: int = 12                 #: h_max bins
    doppler_window: bool = True               #: Hann along slow time (sidelobes of near-DC clutter −31 dB)
    dc_guard_bins: int = 2                    #: cells this close to the DC-removed zero-Doppler bin are left out
    min_snr_db: float = 10.0                  #: a cell's peak over its median power
    weight_power: float = 0.5                 #: cell weight = SNR^p (linear power ratio)
    max_snr_db: float = 40.0                  #: SNR clipped here before weighting
    search: bool = True                       #: coarse grid search over (v_x, v_y) before the passes
    search_sigmas: float = 3.0                #: search half-range per axis = this · the prior's σ …
    max_search_mps: float = 4.0               #: … at most this, at least 2 Doppler bins
    search_steps: int = 20                    #: grid points per half-range (then a local search at Δv/2)
    search_candidates: int = 5                #: search maxima tried besides the prior; the one whose cells …
    inlier_mps: float = 0.03                  #: … within this residual (× the cell's σ ratio) carry the most weight wins
    #: the cells' residual model (:meth:`SpectralRefiner.cell_scale`): σ_i² = σ_d² + (g_y·σ_uy)² + (g_z·σ_uz)², g =
    #: ∂(u·v)/∂(u_y, u_z) = (v_y − v_x·u_y/u_x, v_z − v_x·u_z/u_x); a cell's inlier tolerance is inlier_mps·σ_i/σ_d and
    #: its IRLS weight ∝ (σ_d/σ_i)². Gaussian ML on the cells at the true velocity (val, 4 suites, 2026-12-20): σ_d
    #: 0.013–0.031, σ_uy 0.000–0.010, σ_uz 0.10–0.14 (the robust core, MAD per |g_z| bin: σ_uz ≈ 0.05–0.07). Off
    #: (σ_uy = σ_uz = 0: one fixed tolerance) until 2026-12-21: before the IMU track it raised the inliers at the truth
    #: and the refined share at speed but did not lower the RMSE robustly on val (2026-12-20 H3). Off by default still;
    #: since 2026-12-21 (H21) on for the iq1m-outdoor preset's velocity read-out with the measured σ_uy 0.01 and the
    #: robust core's σ_uz 0.06 (``network.RESIDUAL_MODEL`` in ``network.REFINE_SETTINGS``): with the IMU track picking
    #: the interval, val outdoor-fast refined x / y 0.649 / 0.518 → 0.523 / 0.400 and its trajectories better (summed
    #: RPE of the 23 val traces 0.665 → 0.628); indoor it lowered the per-frame RMSE (dynamic 0.141 → 0.079 in x) but
    #: made the trajectories worse (geometric-mean APE of the 16 indoor val traces up, forward-val-002 RPE 0.010 →
    #: 0.045), so indoor stays flat (benchmarks/RESULTS_refine.md H21)
    doppler_sigma_mps: float = 0.02
    max_inlier_bins: float = 1.0              #: the per-cell tolerance at most this many Doppler bins (see _inliers)
    azimuth_sigma_sine: float = 0.0           #: σ_uy (measured 0.01)
    elevation_sigma_sine: float = 0.0         #: σ_uz (measured 0.13 Gaussian ML, 0.05–0.07 robust core)
    #: the starts' support competition (:meth:`SpectralRefiner._support`) with the residual model too; off: their
    #: support stays the fixed-tolerance one, the residual model weighs the final fit and its weak-support test.
    #: With it on, a track locked one interval low kept winning half the frames of a closed-form aliased ride at
    #: 2.8 m/s (the faster truth's cells gain tolerance but the slower lock's support rises too), and never reset
    #: (tests/velocity/test_imu_track.py)
    support_residual_model: bool = False
    accept_fraction: float = 0.85             #: the prior's cells this consistent (and ≥ 4·min_cells): no search
    min_inlier_fraction: float = 0.3          #: final cells within inlier_mps: fewer (or < min_cells) → prior
    min_azimuth_spread: float = 0.15          #: weighted std of the inliers' u_y below (one moving object) → prior
    #: interval hypotheses (:meth:`SpectralRefiner.intervals`): the network prior shifted by m·2v_max along the
    #: boresight and along its own direction, up to this speed (× v_max; None: the preset's plausible top speed,
    #: :data:`TOP_SPEED_VMAX`), compete with the other starts on inlier support; 0 → off (default: on val they won
    #: the frames' intervals but the extra starts also won wrong locks, benchmarks/RESULTS_refine.md 2026-12-20 H3)
    interval_top_speed_vmax: float | None = 0.0
    #: the starts' and search candidates' cells (the support, :meth:`_support`) from range-windowed beam power: the
    #: front end's range FFT is unwindowed, so a strong near mover's range sidelobes are cells at its azimuth and
    #: Doppler in every range bin (stream val, 2026-12-20: the wrong answers' inliers on walker frames are such
    #: streaks), and they fit any hypothesis through that azimuth. The passes keep the unwindowed cells. Held-out
    #: val: dynamic x / y 0.485 / 0.193 → 0.311 / 0.178, outdoor-fast x 4.09 → 3.51, forward and lateral identical,
    #: scale fit unchanged; but test outdoor-fast x / y 3.74 / 0.40 → 4.07 / 0.58: off (RESULTS_refine.md 2026-12-20 H5)
    support_range_window: bool = False
    #: every pass's cells from range-windowed power (the support's too): held-out val dynamic x 0.485 → 0.296,
    #: outdoor-fast 4.09 → 2.80, but forward y 0.012 → 0.015 and the covariance scale fit 0.41–0.99 against
    #: 0.76–2.23 (REFINE_COV_SCALE would need a refit); off (RESULTS_refine.md 2026-12-20 H5)
    range_window: bool = False
    #: start support = Σ over azimuth beams (width 2/n_cols in sine, the array's resolution) of (inlier weight)^p; 1
    #: is the raw inlier weight. 0.5 rewards angular extent; on the stream val frames it barely moved the walker
    #: frames (indoor x 0.272 → 0.267) and not the interval test (outdoor-fast val x 3.86 → 3.99): off
    support_power: float = 1.0
    passes: int = 2                           #: ±h_min windows around the last solution (val: 3 gives the same RMSE)
    irls_iterations: int = 5                  #: per pass (candidates get 2)
    min_residual_scale_mps: float = 0.005     #: floor of the robust residual scale
    min_cells: int = 12
    max_condition: float = 1e5
    gate_chi2: float = 25.0                   #: Mahalanobis² of v − v0 under Σ0 + Σ above → keep the prior …
    #: … unless an IMU track is given (``track_source`` imu / imu-anchored), v is within this Mahalanobis² of its
    #: prediction under Σ_track + Σ and the prior is not (under Σ_track + Σ0): then the refined answer stands, unfused
    #: (two of three agree, the network prior is the outlier:
    #: ColoRadar handheld test, every frame off by > 0.1 m/s was such a keep, the network 0.5 m/s slow at 1.5 m/s
    #: with σ 0.09); 0 → off
    track_gate_chi2: float = 16.0
    cov_scale: float = 1.0                    #: covariance calibration (fitted per read-out on val scenes)
    sigma_floor_mps: float = 0.003            #: added to each axis' σ (quadrature)
    #: floor of the refined answer's σ_z before the fusion: two elevation rows barely see v_z (monopulse), and
    #: the spectrum's own (DᵀWD)⁻¹ claims far too little there (val: z 1σ coverage 0.43–0.47 without it)
    z_sigma_floor_mps: float = 0.05
    #: set: this read-out takes the front end's row calibration — while the trace's pitch fit is active
    #: (``refine(row_offset_scale < 1)``, :meth:`unrio.velocity.pitch_calib.PitchCalibration.row_offset_scale`) the
    #: rows' offset σ_b is scaled by it and the σ_z floor is this value instead of ``z_sigma_floor_mps``; None: neither
    #: (σ_b and the floor as always, whatever the front end passes). benchmarks/RESULTS_refine.md H24
    calibrated_z_floor_mps: float | None = None
    #: 1σ of the phase offset between the two elevation rows' partial beams (4 channels each): the channels'
    #: residual phase error 6.1° (real, benchmarks/RESULTS_realism.md; the simulator draws 7° × [0.7, 1.3] per
    #: channel) over 4 channels per row → ≈ 5° → σ of the monopulse sine 0.027; see ``_offset_covariance``
    monopulse_phase_sigma_deg: float = 5.0
    #: 1σ of each virtual channel's residual phase error (the simulator's nominal 7°, real 6.1°): a linear phase slope
    #: across the azimuth columns (the LS line through the channels' errors) shifts every azimuth sine by one offset
    #: per radar, ``σ_baz = σ_φ / (180°·√Σ(c − c̄)²)`` over the occupied cells' columns (0.0057 for the AWR1843's 12
    #: cells); it yaws the answer by ≈ ``1.4·v_x·b`` in ``v_y``. 0 → off; see ``_offset_covariance``
    azimuth_phase_sigma_deg: float = 7.0
    #: zero-Doppler / other-bins energy above → at rest (val: ≥ 400 at rest, ≤ 2.1 moving in static scenes;
    #: a large mover in front of a radar at rest keeps it ~1)
    rest_ratio: float = 20.0
    #: … or: the share of occupied beam cells (over the floor by rest_floor_db) that peak at zero Doppler, range-
    #: windowed, at or above this → at rest (:meth:`SpectralRefiner.rest_cell_share`; training stream's val split,
    #: first 1,000 frames: at rest with a walker in view 0.69–1.00 indoors (12 frames), 0.51–0.99 outdoors (7), 1.00
    #: without walkers (60); moving ≥ 0.1 m/s at most 0.33 indoors (531), 0.56 outdoors (346); held-out val suites,
    #: stride 2: ≥ 0.81 at rest on indoor-dynamic, ≤ 0.23 moving on all four); > 1 → off
    rest_cell_share: float = 0.6
    #: the per-cell threshold instead while the IMU says stationary (``refine(imu_still=True)``: the IMU track's
    #: gravity window with no motion onset at its end, :attr:`unrio.velocity.imu_track.ImuTrack.settled`): walkers
    #: in view of a radar at rest take more cells than the 0.6 leaves them (held-out test3 dynamic-004: 30 of 37
    #: at-rest frames answered moving, the IMU track never anchored); None → off. Two cues must agree, so a smooth
    #: ride the IMU mistakes for rest still needs a share no moving frame reached (at most 0.33 indoors, above)
    rest_cell_share_still: float | None = None
    rest_floor_db: float = 15.0               #: a beam cell is occupied this far over the median beam power
    rest_sigma_mps: float = 0.04              #: σ per axis of the at-rest answer v = 0 (≈ one Doppler bin)
    fuse_prior: bool = True                   #: return the product of the refined and the prior Gaussians
    #: the axes (radar frame x, y, z = 0, 1, 2) whose prior information enters that product: the prior's marginal
    #: on them (the others' σ taken as unbounded; the refined answer's correlations still carry it to them). All
    #: three: the full product. The gate still uses the whole prior. Per radar preset and read-out,
    #: :data:`unrio.velocity.network.REFINE_SETTINGS` (ColoRadar velocity: z only, its head's σ_y is ~4× too small on
    #: longboard rides, benchmarks/RESULTS_refine.md H16)
    fuse_prior_axes: tuple[int, ...] = (0, 1, 2)
    #: an anchored IMU track (:class:`unrio.velocity.imu_track.ImuTrack`, ``track_source="imu-anchored"``) whose σ
    #: along the boresight is below this × v_max picks the ambiguity interval outright (the network prior moved into
    #: it); a younger or less certain track competes as the last-answer track does (RESULTS_refine.md H10)
    track_pick_sigma_vmax: float = 0.25
    #: … unless the network prior's own interval is the faster one and has more than this × the picked interval's
    #: inlier support (counted ``challenged`` in ``prior_counts``): what lets a track that locked onto a wrong interval
    #: lose it (its gate then refuses the answer, and ``ImuTrackSettings.reset_after`` such answers reset it). Only
    #: faster: an at-rest anchor makes only too-slow locks (a false "at rest" at a whole number of intervals), and the
    #: support itself favours slower hypotheses (the cells' direction errors weigh ∝ speed; at whole intervals the
    #: static world looks at rest: held-out test outdoor-fast-001 at 7.05 m/s, a v ≈ 0 network prior out-supported the
    #: track 5-fold for 9 frames in a row; on val outdoor-fast, before the "faster" rule, ratio 2 → 5 removed its one
    #: false challenge, x 0.59 → 0.41; with it 2 and 5 give the same val answers). Closed-form frames at 2.8 m/s: the
    #: truth's start support is 2.0–2.8 × the interval below's, so 2 lets a too-slow lock lose
    track_challenge_ratio: float = 2.0
    #: an anchored IMU track's speed less 3σ above this (m/s) skips the at-rest tests (at whole intervals look at rest)
    track_moving_mps: float = 0.5
    #: with a picked interval, the two starts — the network prior moved into it and the IMU track's prediction —
    #: whose answers after their 2 IRLS iterations agree within this (m/s, every axis) are clearly consistent: no
    #: search (counted ``starts_agreed`` in ``prior_counts``); 0 → off. The ``accept_fraction`` test is mis-posed in
    #: forward motion: at the TRUE velocity the share of a frame's cells within ``inlier_mps`` (after the start's 2
    #: iterations) is median 0.58 on val indoor-forward, 0.43 outdoor-fast, 0.60 indoor-dynamic (0.96 lateral), never
    #: ≥ 0.85 forward or outdoor, so every moving forward frame searched. Two independent starts (the network's per
    #: frame, the IMU's propagated) landing on one answer are what the search is for — a wrong prior does not land
    #: there — and the search, spanning the picked track's σ, stays in that answer's basin: replayed on the val
    #: inputs (stride 2) it skipped 136 / 219 searched forward frames, 57 / 197 dynamic, 18 / 207 outdoor-fast,
    #: 9 / 11 lateral; 72 / 12 / 34 / 6 of them bit-identical (no search candidate out-supported the starts), 7
    #: moved by more than 1 cm/s (at most 0.031 m/s), RMSE unchanged (benchmarks/RESULTS_refine.md 2026-12-20 H13)
    start_agree_mps: float = 0.03
    #: an unanchored IMU track (``track_source="imu"``) whose prediction lies in the network prior's ambiguity interval
    #: is one more start (``imu-track``, as a picked interval's): among walkers the network prior and the search around
    #: it miss the static world's answer the IMU-propagated velocity sits on (held-out test3 indoor-dynamic-001: 130
    #: refined frames > 0.1 m/s off, 77 with more inlier support at the truth than at the answer, 56 of them at the
    #: track's start). Never the prior of the gate or the fusion: the answer stays a radar measurement. Measured, off:
    #: per frame better (48 indoor val: 55 frames > 0.05 m/s better, 24 worse), but the trajectories' rule failed
    #: (summed RPE(10 m) 0.995×, frames at NIS > 25 150 → 159; val2 indoor-dynamic-007, a stretch where every answer
    #: is lost, let the track follow wrong answers: APE 1.31×), benchmarks/RESULTS_refine.md H29. False → off
    unanchored_track_start: bool = False
    #: the answer's σ carries the runner-up basin: of the starts and search candidates (their answers after 2 IRLS
    #: iterations) more than ``ambiguity_min_mps`` from the answer in ``v_x`` or ``v_y``, the best supported, at support
    #: ratio ``r`` to the best start's (≥ ``ambiguity_min_ratio``), adds ``r^ambiguity_power · d dᵀ`` (``d`` its
    #: horizontal offset from the answer) to a refined answer's covariance: the error's variance along ``d`` when the
    #: truth is at the alternative with that probability. Held-out val (32 indoor traces, 10,625 refined frames): the
    #: error's projected variance along ``d`` in units of ``|d|²`` is 0.00 / 0.07 / 0.26 / 0.59 / 0.67 / 2.28 for
    #: ``r`` in [0, 0.3) / [0.3, 0.5) / [0.5, 0.7) / [0.7, 0.85) / [0.85, 1) / 1 (``r³``: 0.01 / 0.06 / 0.21 / 0.46 /
    #: 0.78 / 1), and frames with ``r`` ≥ 0.5 are 16–85 % gross (> 0.1 m/s off) against 0.3 % without an
    #: alternative (``experiments/ab/ambiguity.py``). Measured, off: a third fewer frames at NIS > 25 on 80 indoor val
    #: traces (355 → 240) but trajectories neutral (summed RPE 0.995×, APE 1.000×; the rule asked ≤ 0.98× on fresh
    #: sets), benchmarks/RESULTS_refine.md H30. 0 → off
    ambiguity_power: float = 0.0
    ambiguity_min_ratio: float = 0.3
    ambiguity_min_mps: float = 0.1

    def __post_init__(self) -> None:
        if self.fine_azimuth < 4:
            raise ConfigError(f"RefineSettings: field 'fine_azimuth': expected ≥ 4, found {self.fine_azimuth}")
        if self.passes < 1 or self.min_cells < 4 or self.min_half_window < 1:
            raise ConfigError(f"RefineSettings: fields 'passes' ≥ 1, 'min_cells' ≥ 4, 'min_half_window' ≥ 1: "
                              f"found {self.passes}, {self.min_cells}, {self.min_half_window}")
        # p ≤ 0 makes every beam's support 1 (p = 0) or rewards the weakest start (p < 0), NaN every support NaN
        if not self.support_power > 0:
            raise ConfigError(f"RefineSettings: field 'support_power': expected > 0, found {self.support_power}")
        # a negative σ is no σ, a NaN one compares False and silently turns its term off
        if self.rest_cell_share_still is not None and not 0.0 < self.rest_cell_share_still <= 1.0:
            raise ConfigError(f"RefineSettings: field 'rest_cell_share_still': expected in (0, 1] or None, found "
                              f"{self.rest_cell_share_still}")
        if self.calibrated_z_floor_mps is not None and not self.calibrated_z_floor_mps >= 0:
            raise ConfigError(f"RefineSettings: field 'calibrated_z_floor_mps': expected ≥ 0 or None, found "
                              f"{self.calibrated_z_floor_mps}")
        for name in ("azimuth_phase_sigma_deg", "monopulse_phase_sigma_deg"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"RefineSettings: field '{name}': expected ≥ 0 (0 = off), found {getattr(self, name)}")
        if not (0.0 < self.elevation_shrink <= 1.0 and 0.0 <= self.elevation_spread_sine < 0.5):
            raise ConfigError(f"RefineSettings: fields 'elevation_shrink' in (0, 1] and 'elevation_spread_sine' in "
                              f"[0, 0.5): found {self.elevation_shrink}, {self.elevation_spread_sine}")
        for name in ("track_pick_sigma_vmax", "track_challenge_ratio", "track_moving_mps", "start_agree_mps",
                     "ambiguity_power", "ambiguity_min_ratio", "ambiguity_min_mps"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"RefineSettings: field '{name}': expected ≥ 0, found {getattr(self, name)}")
        ax = tuple(self.fuse_prior_axes) if isinstance(self.fuse_prior_axes, (tuple, list)) else ()
        if not (ax and all(isinstance(a, (int, np.integer)) and not isinstance(a, bool) for a in ax)
                and list(ax) == sorted(set(ax)) and set(ax) <= {0, 1, 2}):
            raise ConfigError(f"RefineSettings: field 'fuse_prior_axes': expected increasing distinct axes from "
                              f"(0, 1, 2), found {self.fuse_prior_axes!r}")
        object.__setattr__(self, "fuse_prior_axes", tuple(int(a) for a in ax))


@dataclass
class RefineResult:
    """Refined ``v (3,)`` m/s and ``cov (3, 3)`` (m/s)², or the prior when ``ok`` is False (``reason``)."""

    v: np.ndarray
    cov: np.ndarray
    ok: bool
    reason: str
    n_cells: int = 0
    mahalanobis2: float = float("nan")
    inlier_fraction: float = float("nan")
    azimuth_spread: float = float("nan")  #: weighted std of the inliers' u_y (a static world spans azimuth)
    #: the start that won: ``network``, ``track``, ``between`` (:meth:`SpectralRefiner.priors`) or ``interval``
    #: (:meth:`SpectralRefiner.intervals`: the network prior shifted by whole ambiguity intervals), ``imu`` (the
    #: network prior moved into the interval an anchored IMU track picked, :meth:`SpectralRefiner.picked_priors`)
    prior: str = "network"
    picked: bool = False  #: an anchored IMU track picked the interval (``challenged``: the network's won anyway)


class SpectralRefiner:
    """Refine a prior velocity against one frame's spectrum cube (see the module docstring)."""

    def __init__(self, radar: RadarConfig, cube_shape: tuple[int, int, int, int],
                 settings: RefineSettings | None = None, tdm_compensated: bool = True) -> None:
        self.radar, self.settings = radar, settings or RefineSettings()
        if not tdm_compensated and radar.n_tx > 1:
            raise ConfigError(f"SpectralRefiner: field 'tdm_compensation': expected a TDM-compensated cube for "
                              f"radar '{radar.name}' ({radar.n_tx} TX), found False")
        D, E, A, R = (int(x) for x in cube_shape)
        row, col, n_rows, n_cols = radar.antenna.grid_indices
        if D != radar.chirp_loops or E < n_rows or A < n_cols:
            raise ConfigError(f"SpectralRefiner: field 'cube_shape': expected (D={radar.chirp_loops}, E ≥ {n_rows}, "
                              f"A ≥ {n_cols}, R) for radar '{radar.name}', found {tuple(cube_shape)}")
        self.cube_shape = (D, E, A, R)
        self.n_cols = int(n_cols)
        self.n_doppler, self.dv = D, float(radar.velocity_resolution_mps)
        # occupied grid cells ("later wins" like the spectrum's virtual array) and their TX slot
        winner: dict[tuple[int, int], int] = {}
        rx_of: dict[tuple[int, int], int] = {}
        for t in range(radar.n_tx):
            for r in range(radar.n_rx):
                winner[(int(row[t, r]), int(col[t, r]))] = t
                rx_of[(int(row[t, r]), int(col[t, r]))] = r
        cells = sorted(winner)
        self.cell_tx = np.array([winner[c] for c in cells])
        self.cell_rx = np.array([rx_of[c] for c in cells])
        self.cell_rows = np.array([c[0] for c in cells])
        self.cell_cols = np.array([c[1] for c in cells])
        self.cell_slot = radar.tx_slot[self.cell_tx]
        st = self.settings
        if n_cols > st.fine_azimuth:
            raise ConfigError(f"RefineSettings: field 'fine_azimuth': expected ≥ the array's {n_cols} columns, "
                              f"found {st.fine_azimuth}")
        # fine azimuth bins (uniform in sine, DESIGN.md), elevation steering 0: the rows add coherently
        self.n_az_full = st.fine_azimuth
        sines = 2.0 * (np.arange(st.fine_azimuth) - st.fine_azimuth // 2) / st.fine_azimuth
        inside = np.flatnonzero(np.abs(sines) <= st.max_azimuth_sine)
        self.az_first = int(inside[0])
        self.az_sines = sines[inside[0]:inside[-1] + 1]
        self.n_az = len(self.az_sines)
        self.az_valid = np.ones(self.n_az, dtype=bool)
        fa = (np.arange(st.fine_azimuth) - st.fine_azimuth // 2)[inside[0]:inside[-1] + 1]
        self.steer = np.exp(-2j * np.pi * fa[:, None] * self.cell_cols[None, :] / st.fine_azimuth)  # (J, G)
        # monopulse elevation: cells of the top and bottom rows in the columns both rows share
        self.mono: tuple[np.ndarray, np.ndarray] | None = None
        self._mono_phase = np.exp(-1j * np.pi * self.settings.elevation_offset_sine)
        self.row_step = 1
        rows = np.unique(self.cell_rows)
        if len(rows) >= 2:
            r_lo, r_hi = int(rows[0]), int(rows[1])
            shared = np.intersect1d(self.cell_cols[self.cell_rows == r_lo], self.cell_cols[self.cell_rows == r_hi])
            if len(shared):
                lo = np.flatnonzero((self.cell_rows == r_lo) & np.isin(self.cell_cols, shared))
                hi = np.flatnonzero((self.cell_rows == r_hi) & np.isin(self.cell_cols, shared))
                self.mono, self.row_step = (lo, hi), r_hi - r_lo
        #: σ of the azimuth sine offset the channels' phase errors make (the slope of the LS line through them over
        #: the beams' columns, in sine: phase π·u_y per column)
        cc = self.cell_cols - self.cell_cols.mean()
        self.azimuth_offset_sigma = st.azimuth_phase_sigma_deg / (180.0 * max(float(np.sqrt(np.sum(cc ** 2))), 1e-9))
        self.r0 = min(st.min_range_bin, R - 1)
        tdm = tdm_phase(radar)[:, self.cell_tx, 0, 0].astype(np.complex128)  # the cube's TDM factors (D, G)
        self.hann_m = (tdm * np.conj(np.roll(tdm, 1, axis=0)))[:, :, None].astype(np.complex64)
        self.hann_p = (tdm * np.conj(np.roll(tdm, -1, axis=0)))[:, :, None].astype(np.complex64)
        # inverse of the cube's fftshifted, zero-padded angle DFT at the occupied cells: (G, E·A)
        fe = (np.arange(E) - E // 2)[:, None, None]
        fa = (np.arange(A) - A // 2)[None, :, None]
        inv = np.exp(2j * np.pi * (fe * self.cell_rows[None, None, :] / E + fa * self.cell_cols[None, None, :] / A))
        self.inverse_angle = (inv.reshape(E * A, -1).T / (E * A)).astype(np.complex64)
        self._steer_n: dict[int, np.ndarray] = {}
        self.counts: Counter[str] = Counter()
        self.prior_counts: Counter[str] = Counter()  #: which start won (network / track / between), per frame

    # ---- spectrum side ------------------------------------------------------------------------------
    def virtual_array(self, cube: np.ndarray) -> np.ndarray:
        """The occupied virtual-array cells ``(D, G, R)`` complex64 of one cube (inverse angle FFT)."""
        cube = np.asarray(cube)
        if cube.shape != self.cube_shape or not np.iscomplexobj(cube):
            raise EstimationError(f"SpectralRefiner: field 'cube': expected complex {self.cube_shape}, found "
                                  f"{cube.dtype} {cube.shape}")
        D, E, A, R = self.cube_shape
        x = self.inverse_angle @ cube.reshape(D, E * A, R)[..., self.r0:].astype(np.complex64, copy=False)
        if self.settings.doppler_window:
            # Hann in slow time = the 3-tap kernel (−¼, ½, −¼) along the (circular) Doppler axis; the TDM
            # compensation differs per bin, so the neighbours are re-phased to bin k's (self.hann_m/p)
            # (in place: the same operations, operands in the same order, as 0.5·x − 0.25·(m·roll(x, 1) + p·roll(x, −1)))
            t = np.empty_like(x)
            t[1:], t[0] = x[:-1], x[-1]                                       # roll(x, 1)
            np.multiply(self.hann_m, t, out=t)                                # operand order kept: bit-identical
            u = np.empty_like(x)
            u[:-1], u[-1] = x[1:], x[0]                                       # roll(x, −1)
            np.multiply(self.hann_p, u, out=u)
            t += u
            t *= 0.25
            np.multiply(x, 0.5, out=u)
            u -= t
            x = u
        return np.ascontiguousarray(x, dtype=np.complex64)

    def _steering(self, n: int) -> np.ndarray:
        """``(J, G)`` azimuth steering times the TDM re-compensation of wrap ``n``."""
        if n not in self._steer_n:
            ph = np.exp(-2j * np.pi * n * self.cell_slot / self.radar.n_tx)
            self._steer_n[n] = (self.steer * ph[None, :]).astype(np.complex64)
        return self._steer_n[n]

    def beams(self, x: np.ndarray, n: int) -> np.ndarray:
        """Beamformed cube ``(D, J, R)`` complex64 of the fine azimuth bins for Doppler wrap ``n``."""
        return self._steering(n) @ x

    # ---- one pass: cells around a velocity hypothesis -------------------------------------------------
    def cells(self, x: np.ndarray, v: np.ndarray, cov: np.ndarray, half: int | None = None,
              cache: dict | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cells of one pass: ``(u (N, 3), d (N,) m/s unwrapped radial velocity, snr (N,) linear)``."""
        st = self.settings
        if half is None:
            dirs = self._dirs0()
            sd = float(np.sqrt(np.clip(np.max(np.einsum("ji,ik,jk->j", dirs, cov, dirs)), 0.0, None))) / self.dv
            half = int(np.clip(np.ceil(st.window_sigmas * sd), st.min_half_window, st.max_half_window))
        return self.cells_many(x, np.asarray(v, dtype=np.float64)[None], half, cache)[0]

    def _dirs0(self) -> np.ndarray:
        """``(J, 3)`` directions of the fine azimuth bins with ``u_z = 0``."""
        uy = self.az_sines
        return np.stack([np.sqrt(np.clip(1.0 - uy ** 2, 0.0, None)), uy, np.zeros_like(uy)], axis=-1)

    def _power(self, x: np.ndarray, n: int, cache: dict, windowed: bool = False) -> np.ndarray:
        """Beam power ``(D, J, R)`` float32 of Doppler wrap ``n`` (cached per frame with the beams); ``windowed``:
        of the range-windowed beams (Hann in fast time = the 3-tap kernel (−¼, ½, −¼) on the range bins)."""
        if n not in cache:
            y = self.beams(x, n)
            cache[n] = (y, (y.real ** 2 + y.imag ** 2))
        if not windowed:
            return cache[n][1]
        if ("w", n) not in cache:
            yw = _range_hann(cache[n][0], edges=True)
            cache[("w", n)] = yw.real ** 2 + yw.imag ** 2
        return cache[("w", n)]

    def cells_many(self, x: np.ndarray, V: np.ndarray, half: int, cache: dict | None = None,
                   with_range: bool = False, windowed: bool = False) -> list[tuple[np.ndarray, ...]]:
        """:meth:`cells` of ``C`` velocity hypotheses ``V (C, 3)`` at once (one vectorised pass over the ``C·J``
        azimuth rows, window ±``half`` bins): a list of ``C`` ``(u, d, snr)``, with ``with_range`` ``(u, d, snr,
        range bin)`` (the cube's range bin of each cell, for diagnostics and tests)."""
        st, N = self.settings, self.n_doppler
        cache = {} if cache is None else cache
        windowed = windowed or st.range_window
        J, C = self.n_az, len(V)
        jrow = np.tile(np.arange(J), C)                                           # (C·J,) azimuth bin per row
        crow = np.repeat(np.arange(C), J)                                         # candidate per row
        q0 = (-(V @ self._dirs0().T) / self.dv).ravel()                          # (C·J,)
        offs = np.arange(-half - 1, half + 2)
        Wn = len(offs)
        qr = np.round(q0).astype(int)
        q = qr[:, None] + offs[None, :]                                           # (C·J, W)
        n_wrap = np.floor_divide(q + N // 2, N)
        k = q + N // 2 - n_wrap * N
        R = x.shape[-1]
        n_lo, n_hi = int(n_wrap.min()), int(n_wrap.max())
        if n_lo == n_hi:                                                           # one wrap (the usual case)
            P = self._power(x, n_lo, cache, windowed)[k, jrow[:, None], :]                 # (C·J, W, R)
        else:
            P = np.empty((C * J, Wn, R), dtype=np.float32)
            for n in range(n_lo, n_hi + 1):
                sel = n_wrap == n
                if sel.any():
                    js, ws = np.nonzero(sel)
                    P[js, ws, :] = self._power(x, n, cache, windowed)[k[js, ws], jrow[js], :]
        nk = ("noise", windowed)
        if nk not in cache:  # per-bin median power (every 2nd Doppler and range bin: the floor, cheaply)
            cache[nk] = _median_rows(np.moveaxis(self._power(x, n_lo, cache, windowed)[::2, :, ::2], 1, 0)
                                     .reshape(J, -1))                            # (J,)
        noise = cache[nk][jrow]

        rows_c = np.arange(C * J)[:, None]
        r_idx = np.arange(R)[None, :]

        def at(A: np.ndarray, idx: np.ndarray) -> np.ndarray:  # A[row, idx[row, r], r] (a gather: exact)
            return A[rows_c, idx, r_idx[:, :idx.shape[1]]]

        w = np.argmax(P[:, 1:-1, :], axis=1) + 1                                  # (C·J, R) window index
        p0, pm, pp = at(P, w), at(P, w - 1), at(P, w + 1)
        qs, ks, ns = (a_[rows_c, w] for a_ in (q, k, n_wrap))                     # a_[row, w[row, r]]
        ok = (pm < p0) & (pp < p0) & (pm > 0) & (pp > 0) & (w > 1) & (w < Wn - 2)
        ok &= np.abs(ks - N // 2) > st.dc_guard_bins                             # DC-removed zero Doppler
        ok &= self.az_valid[jrow][:, None]
        snr = p0 / np.maximum(noise[:, None], 1e-30)
        ok &= snr >= 10 ** (st.min_snr_db / 10)
        rows = np.arange(C * J)

        # local maximum in azimuth and range at the peak's Doppler bin (one cell per scatterer): range
        # neighbours share the window; azimuth neighbours (same candidate) are read from their own window
        # where it holds q, else from the beam power
        def azimuth_neighbour(step: int) -> np.ndarray:
            jn = np.broadcast_to((jrow + step)[:, None], w.shape)
            inside = (jn >= 0) & (jn < J)
            rn = np.clip(rows + step, 0, C * J - 1)
            wn = w + (qr - qr[rn])[:, None]
            here = inside & (wn >= 0) & (wn < Wn)
            out = np.where(here, P[rn[:, None], np.clip(wn, 0, Wn - 1), r_idx], 0.0)   # P[rn] not copied whole
            miss = inside & ~here & ok
            if miss.any():  # rare: the neighbour's window does not reach q
                ri = np.broadcast_to(np.arange(R)[None, :], w.shape)
                for n in range(int(ns[miss].min()), int(ns[miss].max()) + 1):
                    m = miss & (ns == n)
                    if m.any():
                        out[m] = self._power(x, int(n), cache, windowed)[ks[m], jn[m], ri[m]]
            return out

        ok &= p0 > 0
        am = azimuth_neighbour(-1)
        ok &= (am < p0) & (am > 0)
        ap = azimuth_neighbour(1)
        ok &= (ap < p0) & (ap > 0)
        if st.range_peaks:
            ok[:, 1:] &= at(P[:, :, :-1], w[:, 1:]) <= p0[:, 1:]
            ok[:, :-1] &= at(P[:, :, 1:], w[:, :-1]) <= p0[:, :-1]
        row_sel, r_sel = np.nonzero(ok)
        empty = (np.zeros((0, 3)), np.zeros(0), np.zeros(0)) + ((np.zeros(0, dtype=int),) if with_range else ())
        if len(row_sel) == 0:
            return [empty] * C

        def vertex(a, b, c):
            la, lb, lc = np.log(a), np.log(b), np.log(c)
            den = la - 2 * lb + lc
            return np.clip(np.where(den < 0, 0.5 * (la - lc) / np.where(den < 0, den, -1.0), 0.0), -0.5, 0.5)

        sel = (row_sel, r_sel)
        j_sel = jrow[row_sel]
        b0 = p0[sel].astype(np.float64)
        dd = vertex(pm[sel].astype(np.float64), b0, pp[sel].astype(np.float64))
        d = (qs[sel] + dd) * self.dv
        da = vertex(am[sel].astype(np.float64), b0, ap[sel].astype(np.float64))
        uy = 2.0 * (j_sel + self.az_first + da - self.n_az_full // 2) / self.n_az_full
        uz = np.zeros_like(uy)
        ns_sel, ks_sel = ns[sel], ks[sel]
        if self.mono is not None:                                                 # elevation by monopulse
            lo, hi = self.mono
            for n in np.unique(ns_sel):
                m = ns_sel == n
                a = self._steering(int(n))[j_sel[m]]                              # (M, G)
                xs = x[ks_sel[m], :, r_sel[m]]                                    # (M, G)
                y_lo = np.einsum("mg,mg->m", a[:, lo], xs[:, lo])
                y_hi = np.einsum("mg,mg->m", a[:, hi], xs[:, hi])
                uz[m] = np.angle(y_hi * np.conj(y_lo) * self._mono_phase) / (np.pi * self.row_step)
            uz = np.clip(uz, -st.max_elevation_sine, st.max_elevation_sine)
        r2 = uy ** 2 + uz ** 2
        good = r2 < 1.0
        u = np.stack([np.sqrt(np.clip(1.0 - r2, 0.0, None)), uy, uz], axis=-1)
        snr_c = np.minimum(snr[sel], 10 ** (st.max_snr_db / 10))
        c_sel = crow[row_sel]
        out = []
        rb = r_sel + self.r0
        for c in range(C):
            m = good & (c_sel == c)
            out.append((u[m], d[m], snr_c[m]) + ((rb[m],) if with_range else ()))
        return out

    def search(self, x: np.ndarray, v0: np.ndarray, cov0: np.ndarray, cache: dict) -> list[np.ndarray]:
        """Coarse-to-fine grid search of ``(v_x, v_y)`` (``v_z`` from the prior) for the static-world score
        ``Σ_j log(1 + SNR_j)`` of the range-summed power on the predicted Doppler curve. Returns the best
        ``search_candidates`` local maxima (m/s), best first."""
        st, N, dv = self.settings, self.n_doppler, self.dv
        if "C" not in cache:
            cache["C"] = x @ np.conj(np.swapaxes(x, -1, -2))                    # (D, G, G), range-summed
        C = cache["C"]
        J = self.n_az
        dirs = np.stack([np.sqrt(np.clip(1.0 - self.az_sines ** 2, 0.0, None)), self.az_sines, np.zeros(J)], -1)
        sig = np.sqrt(np.clip(np.diag(cov0)[:2], 0.0, None))
        half = np.clip(st.search_sigmas * sig, 2 * dv, st.max_search_mps)
        # unwrapped power table over the Doppler bins any candidate can reach
        reach = np.abs(dirs[:, :2]).max(0) @ (np.abs(v0[:2]) + half) + abs(v0[2])
        q_lo, q_hi = int(np.floor(-reach / dv)) - 2, int(np.ceil(reach / dv)) + 2
        qs = np.arange(q_lo, q_hi + 1)
        n_q = np.floor_divide(qs + N // 2, N)
        k_q = qs + N // 2 - n_q * N
        U = np.empty((len(qs), J))
        for n in range(int(n_q.min()), int(n_q.max()) + 1):
            key = ("Pbar", int(n))
            if key not in cache:
                a = self._steering(int(n))
                t = np.matmul(a[None], C)                                       # (D, J, G)
                cache[key] = np.einsum("kjg,jg->kj", t, np.conj(a)).real
            m = n_q == n
            U[m] = cache[key][k_q[m]]
        noise = np.maximum(np.median(cache[("Pbar", int(n_q.min()))], axis=0), 1e-30)
        L = np.log1p(U / noise[None, :])
        L[np.abs(k_q - N // 2) <= st.dc_guard_bins] = 0.0                        # DC-removed zero Doppler
        def scores(center, half, step):
            w = int(np.ceil(float(np.max(step)) / (2 * dv)))
            Lw = maximum_filter1d(L, size=2 * w + 1, axis=0, mode="nearest") if w > 0 else L
            gx = center[0] + np.arange(-np.ceil(half[0] / step[0]), np.ceil(half[0] / step[0]) + 1) * step[0]
            gy = center[1] + np.arange(-np.ceil(half[1] / step[1]), np.ceil(half[1] / step[1]) + 1) * step[1]
            VX, VY = np.meshgrid(gx, gy, indexing="ij")
            q = np.rint(-(dirs[:, 0, None] * VX.ravel()[None] + dirs[:, 1, None] * VY.ravel()[None]
                          + dirs[:, 2, None] * center[2]) / dv).astype(int) - q_lo
            sc = Lw[np.clip(q, 0, len(qs) - 1), np.arange(J)[:, None]].sum(0)
            return np.stack([VX.ravel(), VY.ravel(), np.full(VX.size, center[2])], -1), sc

        V, sc = scores(v0, half, half / st.search_steps)
        picks: list[np.ndarray] = []
        top = V[np.argsort(-sc)[:400]]                  # the best few, at least 4 Doppler bins apart
        free = np.ones(len(top), dtype=bool)
        while free.any() and len(picks) < st.search_candidates:
            b = int(np.argmax(free))
            picks.append(top[b])
            free &= np.abs(top[:, :2] - top[b, :2]).max(axis=1) > 4 * dv
        out: list[np.ndarray] = []
        for p in picks:                                 # each refined on a local grid at Δv/2, duplicates dropped
            Vf, sf = scores(p, 2 * half / st.search_steps, np.full(2, 0.5 * dv))
            c = Vf[int(np.argmax(sf))]
            if all(np.abs(c[:2] - o[:2]).max() > 2 * dv for o in out):
                out.append(c)
        return out

    def _irls(self, u: np.ndarray, d: np.ndarray, w0: np.ndarray, v: np.ndarray,
              iterations: int | None = None, final: bool = True, model: bool = True
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cauchy IRLS from ``v``: the iterations solve the 3×3 normal equations inline (no per-call overhead);
        with ``final`` the last one goes through :func:`unrio.geometry.wls_velocity` (covariance, condition
        check). ``model``: the cells' residual model weighs them (:meth:`cell_scale`; False: all alike).
        :class:`EstimationError` for an ill-conditioned system."""
        st = self.settings
        cov = np.eye(3)
        n_it = st.irls_iterations if iterations is None else iterations
        sc = self.cell_scale(u, v, model)                # per-cell σ ratio at the start (fixed in the call)
        w0 = w0 / sc ** 2
        w = w0 / w0.mean()
        for i in range(n_it):
            r = (d + u @ v) / sc
            s = max(1.4826 * _median(np.abs(r)), st.min_residual_scale_mps)
            w = w0 / (1.0 + (r / (CAUCHY_C * s)) ** 2)
            w = w / w.mean()
            if final and i == n_it - 1:
                v, cov = wls_velocity(d[None], -np.log(w)[None], u[None], max_condition=st.max_condition)
            else:
                wu = u * w[:, None]
                A = wu.T @ u
                ev = np.linalg.eigvalsh(A)
                if not (ev[0] > 0 and ev[-1] <= st.max_condition * ev[0]):
                    raise EstimationError(f"SpectralRefiner: field 'cells': expected a well-conditioned DᵀWD "
                                          f"(≤ {st.max_condition:g}), found eigenvalues {ev.tolist()}")
                v = np.linalg.solve(A, -(wu.T @ d))
        return v, cov, w

    def cell_directions(self, u: np.ndarray, d: np.ndarray, snr: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The final passes' cells with ``u_x`` the conditional mean given the monopulse sine ``m``:
        ``u_x = √(1 − u_y² − (k·m)² − s²)`` (``elevation_shrink`` k, ``elevation_spread_sine`` s; cells left with
        ``u_x ≤ 0`` dropped). Only the fit of the chosen start sees it: the starts' support competition and the search
        keep the centroid directions (which hypothesis is the static world does not hinge on a 0.2 % longer ``u_x``,
        and with the model there the val dynamic frames' winners changed chaotically, H23)."""
        st = self.settings
        if st.elevation_shrink == 1.0 and st.elevation_spread_sine == 0.0:
            return u, d, snr
        ux2 = u[:, 0] ** 2 + (1.0 - st.elevation_shrink ** 2) * u[:, 2] ** 2 - st.elevation_spread_sine ** 2
        keep = ux2 > 0.0
        u = u[keep]                         # boolean indexing copies: u_x is set on the copy
        u[:, 0] = np.sqrt(ux2[keep])
        return u, d[keep], snr[keep]

    def cell_scale(self, u: np.ndarray, v: np.ndarray, model: bool = True) -> np.ndarray:
        """``(N,)`` ratio ``σ_i / σ_d`` of each cell's residual σ to the Doppler-only σ at velocity ``v``.

        A cell's direction is measured: its azimuth sine to ``σ_uy`` (sub-bin interpolation, mixed scatterers)
        and its monopulse elevation sine to ``σ_uz`` (cells that mix ground-bounce images or floor and ceiling).
        The residual ``d + u·v`` then has ``σ_i² = σ_d² + (g_y·σ_uy)² + (g_z·σ_uz)²`` with ``g = ∂(u·v)/∂(u_y,
        u_z)`` at ``u_x = √(1 − u_y² − u_z²)``: ``g_z = v_z − v_x·u_z/u_x``. It grows with the speed: at 4.5 m/s
        a cell at ``u_z = 0.3`` has ``σ_i ≈ 0.18`` m/s against ``σ_d ≈ 0.02``, and one fixed inlier tolerance
        counts it out (val outdoor-fast: 21–62 % of the cells within 0.03 m/s at the TRUE velocity)."""
        st = self.settings
        if not model or (st.azimuth_sigma_sine <= 0 and st.elevation_sigma_sine <= 0):
            return np.ones(len(u))
        ux = np.maximum(u[:, 0], 1e-3)
        gy = (v[1] - v[0] * u[:, 1] / ux) * st.azimuth_sigma_sine
        gz = (v[2] - v[0] * u[:, 2] / ux) * st.elevation_sigma_sine
        return np.sqrt(1.0 + (gy * gy + gz * gz) / st.doppler_sigma_mps ** 2)

    # ---- the refinement ------------------------------------------------------------------------------
    def _support(self, found, starts: np.ndarray) -> list[tuple[float, bool, np.ndarray]]:
        """Per start ``(support, clearly consistent, v after 2 IRLS iterations)`` from its cells: support = the
        inlier weight, or with ``support_power`` p ≠ 1 the sum over azimuth beams (``2/n_cols`` wide in sine) of the
        beam's inlier weight to the p; "clearly consistent" counts the inliers as before."""
        st = self.settings
        out = []
        width = 2.0 / self.n_cols
        for (u, d, snr), c in zip(found, starts, strict=True):
            if len(d) < st.min_cells:
                out.append((-1.0, False, c))
                continue
            try:
                w0 = snr ** st.weight_power
                vc, _, _ = self._irls(u, d, w0, c, 2, final=False, model=st.support_residual_model)
            except EstimationError:
                out.append((-1.0, False, c))
                continue
            inl = self._inliers(u, d, vc, model=st.support_residual_model)
            if st.support_power == 1.0:
                sup = float(np.sum(w0[inl]))
            else:
                W = np.bincount(np.floor((u[inl, 1] + 1.0) / width).astype(int), weights=w0[inl])
                sup = float(np.sum(W ** st.support_power))
            out.append((sup, bool(inl.mean() >= st.accept_fraction
                                                      and inl.sum() >= 4 * st.min_cells), vc))
        return out

    def _starts_agree(self, a: tuple[float, bool, np.ndarray], b: tuple[float, bool, np.ndarray]) -> bool:
        """Whether two starts' :meth:`_support` entries both have inliers (support > 0) and answers (after their 2
        IRLS iterations) within ``start_agree_mps`` on every axis (0: never)."""
        tol = self.settings.start_agree_mps
        return bool(tol > 0 and a[0] > 0 and b[0] > 0 and np.abs(a[2] - b[2]).max() <= tol)

    def _inliers(self, u: np.ndarray, d: np.ndarray, v: np.ndarray, model: bool = True) -> np.ndarray:
        """Cells within their tolerance ``inlier_mps·σ_i/σ_d`` (:meth:`cell_scale`), at most ``max_inlier_bins``
        Doppler bins: a cell is the peak inside the hypothesis' window, so a tolerance near the window's width
        counts every cell and wrong locks gain support (val: a cap at 2 bins let them win more often than 1).

        Support stays the SNR-weighted inlier count, not information-weighted: weighting by ``(σ_d/σ_i)²``
        penalises the fast hypotheses, whose cells are less certain (val outdoor-fast-val-002 at 7.7 m/s, the
        truth against its boresight aliases m = −3…−1: won 85 of 86 frames unweighted, 54 weighted, 82 with
        the fixed 0.03 m/s tolerance)."""
        st = self.settings
        tol = np.minimum(st.inlier_mps * self.cell_scale(u, v, model),
                         max(st.inlier_mps, st.max_inlier_bins * self.dv))
        return np.abs(d + u @ v) < tol

    def priors(self, v0: np.ndarray, cov0: np.ndarray, track: tuple[np.ndarray, np.ndarray] | None,
               imu_start: bool = False) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The start hypotheses ``(name, v, cov)``: the network prior; with a tracked prior ``(v_t, Σ_t)`` whose
        ambiguity interval differs from the network prior's (along the boresight, ``m = round((v_t,x −
        v0,x) / 2·v_max) ≠ 0``) also the track (``track``) and the intervals between (``between``: the track
        shifted by whole intervals ``2·v_max`` toward the network prior). Within one interval the network prior
        and the search decide alone (a track that inherited a wrong lock must not override them), unless ``imu_start``
        (an unanchored IMU track with :attr:`RefineSettings.unanchored_track_start`): then the track's prediction is
        one more start (``imu-track``), competing on support like the others."""
        out = [("network", v0, cov0)]
        if track is None:
            return out
        vt, ct = (np.asarray(a, dtype=np.float64) for a in track)
        step = self.dv * self.n_doppler                                  # one ambiguity interval (2·v_max)
        m = int(np.round((v0[0] - vt[0]) / step))
        if m == 0:
            if imu_start:
                out.append(("imu-track", vt, ct))
            return out
        out.append(("track", vt, ct))
        for i in range(1, abs(m)):
            out.append(("between", vt + np.sign(m) * i * step * np.array([1.0, 0.0, 0.0]), ct))
        return out

    def track_picks(self, track: tuple[np.ndarray, np.ndarray] | None) -> bool:
        """Whether an anchored IMU track ``(v_t, Σ_t)`` is certain enough along the boresight to pick the interval:
        ``σ_t,x < track_pick_sigma_vmax · v_max``."""
        if track is None:
            return False
        c = float(np.asarray(track[1], dtype=np.float64)[0, 0])
        return bool(c >= 0 and np.sqrt(c) < self.settings.track_pick_sigma_vmax * self.radar.max_velocity_mps)

    def _into_interval(self, v0: np.ndarray, v_ref: np.ndarray) -> tuple[int, np.ndarray]:
        """``(m, v0 + m·2v_max·e_x)``: the network prior moved by whole intervals along the boresight into the one
        of ``v_ref``."""
        step = self.dv * self.n_doppler
        m = int(np.round((float(v_ref[0]) - float(v0[0])) / step))
        return m, v0 + m * step * np.array([1.0, 0.0, 0.0])

    def picked_priors(self, v0: np.ndarray, cov0: np.ndarray, track: tuple[np.ndarray, np.ndarray]
                      ) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The starts when an anchored IMU track picks the interval: the network prior moved into the track's
        interval (``imu``; ``network`` when it already is there), the track's own prediction (``imu-track``: an
        accurate start lets the refiner skip its search; never the prior of the gate or the fusion, so the answer
        stays a radar measurement the back end can fuse with its own IMU) and, when the two intervals differ, the
        unmoved network prior as the challenger (``network``)."""
        vt, ct = (np.asarray(a, dtype=np.float64) for a in track)
        m, vm = self._into_interval(v0, vt)
        out = [("imu" if m else "network", vm, cov0), ("imu-track", vt, ct)]
        if m:
            out.append(("network", v0, cov0))
        return out

    def intervals(self, v0: np.ndarray, cov0: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The interval hypotheses ``("interval", v, Σ0)``: ``v0 + m·2v_max·e``, ``m ≠ 0``, for ``e`` the boresight
        and ``v0``'s own direction (when it is 10° or more off the boresight and ``|v0|`` ≥ a quarter interval).
        Kept: ``|v| ≤`` the plausible top speed (``interval_top_speed_vmax``·v_max) and the shifted interval's near
        edge within ``search_sigmas`` of the prior's σ along ``e`` — the network's σ_x covers its wrong-interval
        frames (val: 111 of 112 frames off by more than v_max have 3σ_x ≥ v_max), and a confident prior costs no
        extra start. A static scatterer at ``u`` sees the shift as ``m·2v_max·(u·e)``, a whole number of
        intervals only at ``u·e = 1``: the off-boresight cells (and the TX slot phases of the wrap,
        :meth:`_steering`) tell the hypotheses apart in one :meth:`cells_many` pass."""
        st = self.settings
        k = st.interval_top_speed_vmax
        if k is None:
            k = TOP_SPEED_VMAX.get(self.radar.name, DEFAULT_TOP_SPEED_VMAX)
        top = k * self.radar.max_velocity_mps
        if top <= 0:
            return []
        step = self.dv * self.n_doppler
        dirs = [np.array([1.0, 0.0, 0.0])]
        sp = float(np.linalg.norm(v0))
        if sp >= 0.25 * step and v0[0] / sp < np.cos(np.radians(10.0)):
            dirs.append(v0 / sp)
        M = int(np.ceil((top + sp) / step))
        out = []
        for e in dirs:
            reach = st.search_sigmas * float(np.sqrt(max(e @ cov0 @ e, 0.0)))   # what the prior does not rule out
            for m in range(-M, M + 1):
                v = v0 + m * step * e
                if m != 0 and np.linalg.norm(v) <= top and (abs(m) - 0.5) * step <= reach:
                    out.append(("interval", v, cov0))
        return out

    def refine(self, cube: np.ndarray, v0: np.ndarray, cov0: np.ndarray, dc: np.ndarray | None = None,
               track: tuple[np.ndarray, np.ndarray] | None = None, track_source: str = "last",
               row_offset_scale: float = 1.0, imu_still: bool = False) -> RefineResult:
        """Refine ``v0 (3,)`` m/s with covariance ``cov0 (3, 3)`` against ``cube (D, E, A, R)``; ``dc
        (n_tx, n_rx, R)`` (optional: the zero-Doppler content DC removal took out) enables the at-rest test.
        ``track``: a tracked prior ``(v (3,), cov (3, 3))`` (:class:`PriorTrack`), a second start whose
        ambiguity interval competes with the network prior's on inlier support; the winner (``prior`` of the
        result) is the prior of the gate and the fusion. ``track_source``: ``last`` (:class:`PriorTrack`), ``imu``
        (an IMU track not anchored at rest: it competes the same way, but a winning track start hands the gate and
        the fusion the network prior moved into its interval — the IMU never enters the answer) or ``imu-anchored``
        (an IMU track anchored at rest: with a boresight σ below ``track_pick_sigma_vmax``·v_max it picks the
        interval, :meth:`picked_priors`; the network's own interval wins only with ``track_challenge_ratio`` × its
        support). ``row_offset_scale`` in (0, 1]: below 1 while the trace's pitch fit is active (it removes the
        rows' offset from the answer); a read-out with ``calibrated_z_floor_mps`` set then scales the offset's σ_b by
        it and floors σ_z at ``calibrated_z_floor_mps``; other read-outs ignore it. ``imu_still``: the IMU says
        stationary over this frame's last quarter second (and no motion onset); the per-cell at-rest test then uses
        ``rest_cell_share_still`` where that is set."""
        if not 0.0 < row_offset_scale <= 1.0:
            raise ConfigError(f"SpectralRefiner.refine: field 'row_offset_scale': expected in (0, 1], found "
                              f"{row_offset_scale}")
        st = self.settings
        row_scale = float(row_offset_scale) if st.calibrated_z_floor_mps is not None else 1.0
        if track_source not in ("last", "imu", "imu-anchored"):
            raise ConfigError(f"SpectralRefiner.refine: field 'track_source': expected 'last', 'imu' or "
                              f"'imu-anchored', found {track_source!r}")
        picked = False
        v0 = np.asarray(v0, dtype=np.float64).reshape(3)
        cov0 = np.asarray(cov0, dtype=np.float64).reshape(3, 3)
        pv, pc, won = v0, cov0, "network"   # the prior that won

        def keep(reason: str, n: int = 0, m2: float = float("nan"), frac: float = float("nan"),
                 spread: float = float("nan")) -> RefineResult:
            # the prior that won the starts is kept: the network prior, or a tracked prior whose interval the
            # spectrum supported better (its covariance grown by a_max·Δt: honest, and it is never fed back); an
            # interval hypothesis is no measurement of its own: without a refined answer the network prior stays
            self.counts[reason] += 1
            if won == "interval":
                return RefineResult(v0.copy(), cov0.copy(), False, reason, n, m2, frac, spread, "network")
            return RefineResult(pv.copy(), pc.copy(), False, reason, n, m2, frac, spread, won, picked)

        if not (np.isfinite(v0).all() and np.isfinite(cov0).all()):
            return keep("nonfinite_prior")
        if track is not None and not (np.isfinite(track[0]).all() and np.isfinite(track[1]).all()):
            track = None
        cube = np.asarray(cube)
        if not np.isfinite(cube).all():
            return keep("nonfinite_cube")
        x = self.virtual_array(cube)
        # at rest the static world sits in the zero-Doppler bin DC removal took out: v = 0 (decided before any
        # cell is looked at, so a frame at rest costs only the virtual array)
        cache: dict = {}
        rest_cov = st.rest_sigma_mps ** 2 * np.eye(3)
        # an anchored IMU track that is clearly moving (speed − 3σ > track_moving_mps) overrules the at-rest tests: at
        # whole multiples of 2·v_max along the boresight the static world wraps to zero Doppler and looks at rest
        # (held-out test outdoor-fast-001 at 7.1 m/s = 3.97 v_max: 16 frames in a row "at rest")
        moving = track is not None and track_source == "imu-anchored" and (
            float(np.linalg.norm(track[0])) - 3.0 * float(np.sqrt(max(np.trace(track[1]), 0.0)))
            > st.track_moving_mps)
        # clearly moving, the per-cell at-rest test cannot change the answer (its firing is overruled): not run (a
        # fifth of a moving frame's refine, H13; ``rest_overruled`` then counts the energy test's firings only)
        share = (st.rest_cell_share_still if imu_still and st.rest_cell_share_still is not None
                 else st.rest_cell_share)
        if dc is not None and (self.dc_ratio(dc, x) >= st.rest_ratio or (
                share <= 1 and not moving and self.rest_cell_share(dc, x, cache) >= share)):
            if moving:
                self.prior_counts["rest_overruled"] += 1
            else:
                return self._finish(np.zeros(3), rest_cov, pv, pc, "at_rest", 0,
                                    float("nan"), float("nan"), keep, won, picked)
        v, half = v0, None
        u = d = w = None
        found: list[list] = []   # the starts' and search candidates' _support entries (for the ambiguity term)
        if st.search:  # starts: the priors (their windows), then the search maxima; keep the best supported
            picked = track_source == "imu-anchored" and self.track_picks(track)
            pri = (self.picked_priors(v0, cov0, track) if picked
                   else self.priors(v0, cov0, track, st.unanchored_track_start and track_source == "imu")
                   + self.intervals(v0, cov0))
            starts = np.stack([p[1] for p in pri])
            sup = self._support(self.cells_many(x, starts, st.min_half_window + 1, cache,
                                                windowed=st.support_range_window), starts)
            found.append(sup)
            # with a picked interval only its starts (0, 1) compete, unless the challenger (2: the same network prior in
            # its own, faster interval) clearly out-supports it in the picked one (0; not the track's own start, which
            # sits on the track and would out-support any network prior by its accuracy alone)
            cand_i = [0, 1] if picked else list(range(len(pri)))
            if picked and len(pri) == 3 and float(np.linalg.norm(pri[2][1])) > float(np.linalg.norm(pri[0][1])) and (
                    sup[2][0] > st.track_challenge_ratio * sup[0][0]):
                cand_i = [2]
                self.prior_counts["challenged"] += 1
            i_best = max(cand_i, key=lambda i: sup[i][0])
            best = (sup[i_best][0], sup[i_best][2], i_best)
            ok_i = [i for i in cand_i if sup[i][1]]
            if not ok_i and picked and cand_i == [0, 1] and self._starts_agree(sup[0], sup[1]):
                ok_i = cand_i   # the picked interval's two starts land on one answer: the better supported, no search
                self.prior_counts["starts_agreed"] += 1
            if ok_i:  # the best supported of the clearly consistent priors: no search
                i_best = max(ok_i, key=lambda i: sup[i][0])
                best = (sup[i_best][0], sup[i_best][2], i_best)
            else:  # no prior is clearly right: search around the best supported one, candidates in one pass
                # (within the picked interval: over the IMU track's σ, not the network prior's)
                reach = pri[1][2] if picked and i_best != 2 else pri[i_best][2]
                cands = self.search(x, pri[i_best][1], reach, cache)
                if cands:
                    cs = np.stack(cands)
                    found.append(self._support(self.cells_many(x, cs, st.min_half_window + 1, cache,
                                                               windowed=st.support_range_window), cs))
                    for s_ in found[-1]:
                        if s_[0] > best[0]:
                            best = (s_[0], s_[2], i_best)
            v, half = best[1], st.min_half_window
            won, pv, pc = pri[best[2]]
            if won == "imu-track":   # the IMU's own start: the gate's and fusion's prior stays the network's
                self.prior_counts["imu_track_start"] += 1
                won, pv, pc = pri[0]
            elif won in ("track", "between") and track_source != "last":  # an IMU track's interval, the network prior
                pv, pc = self._into_interval(v0, pv)[1], cov0
            elif won in ("network", "interval"):  # the prior of the gate and the fusion: the network prior's
                # interval hypothesis nearest the answer (a start's IRLS may have left its interval)
                cand = [p_ for p_ in pri if p_[0] in ("network", "interval")]
                won, pv, pc = min(cand, key=lambda p_: float(np.sum((p_[1] - v) ** 2)))
            self.prior_counts[won] += 1
        Ainv = np.eye(3)
        n_in, frac, spread = 0, float("nan"), float("nan")
        try:
            for _ in range(st.passes):
                u, d, snr = self.cells(x, v, cov0, half, cache)
                u, d, snr = self.cell_directions(u, d, snr)
                if len(d) < st.min_cells:
                    break
                v, Ainv, w = self._irls(u, d, snr ** st.weight_power, v)
                half = st.min_half_window
        except EstimationError:
            d = None
        if d is None:
            return keep("ill_conditioned")
        n = len(d)
        if n >= st.min_cells:
            r = d + u @ v
            inl = self._inliers(u, d, v)
            n_in = int(inl.sum())
            frac = n_in / max(n, 1)
            wi = w[inl] / max(float(w[inl].sum()), 1e-300)
            spread = float(np.sqrt(np.sum(wi * (u[inl, 1] - np.sum(wi * u[inl, 1])) ** 2))) if n_in else 0.0
        if n < st.min_cells:
            return keep("too_few_cells", n)
        if n_in < st.min_cells or frac < st.min_inlier_fraction or spread < st.min_azimuth_spread:
            return keep("weak_support", n, float("nan"), frac, spread)
        s2 = float(np.sum(w * r * r) / max(n - 3, 1))
        cov = st.cov_scale * s2 * Ainv + st.sigma_floor_mps ** 2 * np.eye(3)
        cov = cov + self._offset_covariance(u, w, v, row_scale)
        cov = 0.5 * (cov + cov.T)
        floor = st.calibrated_z_floor_mps if row_scale < 1.0 else st.z_sigma_floor_mps
        cov[2, 2] += max(floor ** 2 - cov[2, 2], 0.0)   # adds to the diagonal: stays PD
        imu = (track if track is not None and track_source != "last" and st.track_gate_chi2 > 0 else None)
        res = self._finish(v, cov, pv, pc, "refined", n, frac, spread, keep, won, picked, imu)
        if res.ok and st.ambiguity_power > 0 and found:
            res.cov = res.cov + self.ambiguity_covariance(res.v, [(s_[0], s_[2]) for f in found for s_ in f])
        return res

    def ambiguity_covariance(self, v: np.ndarray, alts: list[tuple[float, np.ndarray]]) -> np.ndarray:
        """``(3, 3)``: the runner-up basin's term ``r^p · d dᵀ`` for the answer ``v`` among ``alts`` (support, answer
        after 2 IRLS iterations) of the starts and search candidates (:attr:`RefineSettings.ambiguity_power`); zeros
        without an alternative (counted ``ambiguous`` in ``prior_counts`` otherwise)."""
        st = self.settings
        out = np.zeros((3, 3))
        top = max(a for a, _ in alts)
        if not top > 0:
            return out
        far = [(a, c) for a, c in alts if np.abs(np.asarray(c)[:2] - v[:2]).max() > st.ambiguity_min_mps]
        if not far:
            return out
        a, c = max(far, key=lambda ac: ac[0])
        r = a / top
        if r < st.ambiguity_min_ratio:
            return out
        dd = np.zeros(3)
        dd[:2] = np.asarray(c)[:2] - v[:2]
        self.prior_counts["ambiguous"] += 1
        return r ** st.ambiguity_power * np.outer(dd, dd)

    def _offset_covariance(self, u: np.ndarray, w: np.ndarray, v: np.ndarray, row_scale: float = 1.0) -> np.ndarray:
        """``(3, 3)`` covariance of the answer from the two direction offsets the channels' residual phase errors make.

        **Rows.** The phase offset between the two rows' partial beams shifts every monopulse sine by one ``b`` per
        radar; the cells' directions then read ``u_z + b`` and ``u_x − b·u_z/u_x``, and the WLS answer moves by
        ``J·b``, ``J = −(DᵀWD)⁻¹ DᵀW g``, ``g_i = ∂(u_i·v)/∂b = v_x·u_z/u_x − v_z``: about ``(0, 0, v_x·⟨1/u_x⟩)``, a
        pitch of the velocity by ``b/u_x``. The Doppler cannot tell that pitch from a real ``v_z`` (a shifted
        elevation axis is a tilted radar); ``σ_b = monopulse_phase_sigma_deg / (180°·Δrow)``.

        **Columns.** The same errors' linear phase slope across the azimuth columns shifts every azimuth sine by
        one ``b_az``: ``u_y + b_az``, ``u_x → √(1 − u_y² − u_z²)``, so ``g_i = v_y − v_x·u_y/u_x`` and ``J`` ≈
        ``(−v_y, v_x·⟨u_y²/u_x⟩/⟨u_y²⟩, 0)``: in forward motion a yaw (σ_y ∝ v_x), in pure lateral motion σ_x ∝ v_y
        and no σ_y; ``σ_baz`` = :attr:`azimuth_offset_sigma` (``azimuth_phase_sigma_deg``). ``row_scale``: the factor
        on σ_b (:meth:`refine`'s row calibration)."""
        st = self.settings
        out = np.zeros((3, 3))
        if len(u) < 3:
            return out
        wu = u * w[:, None]
        A = wu.T @ u
        ux = np.maximum(u[:, 0], 1e-3)
        if self.mono is not None and st.monopulse_phase_sigma_deg > 0:
            sb = row_scale * st.monopulse_phase_sigma_deg / (180.0 * self.row_step)
            J = -np.linalg.solve(A, wu.T @ (v[0] * u[:, 2] / ux - v[2]))
            out += sb ** 2 * np.outer(J, J)
        if st.azimuth_phase_sigma_deg > 0:
            J = -np.linalg.solve(A, wu.T @ (v[1] - v[0] * u[:, 1] / ux))
            out += self.azimuth_offset_sigma ** 2 * np.outer(J, J)
        return out

    def _finish(self, v, cov, v0, cov0, reason, n, frac, spread, keep, prior="network",
                picked: bool = False, imu_track: tuple[np.ndarray, np.ndarray] | None = None) -> RefineResult:
        """The consistency gate against the prior and the optional fusion with it.

        ``imu_track``: an IMU track's prediction ``(v, cov)``. A refined answer the (network) prior's gate refuses
        but the track's gate (``track_gate_chi2``) accepts, while the same gate refuses the prior, is the answer, not
        fused with the prior it disagrees with (counted ``track_gate`` in ``prior_counts``): two of the three agree,
        the network prior is the outlier, and the IMU only gates, it never enters the answer."""
        st = self.settings
        if not (np.isfinite(v).all() and np.isfinite(cov).all()):
            return keep("nonfinite", n)
        dv = v - v0
        try:
            m2 = float(dv @ np.linalg.solve(cov0 + cov, dv))
        except np.linalg.LinAlgError:
            return keep("ill_conditioned", n)
        fuse = st.fuse_prior
        if not m2 <= st.gate_chi2:
            if imu_track is None:
                return keep("prior_disagreement", n, m2, frac, spread)
            # two of three: the answer agrees with the track, and the prior does not (the prior is the outlier)
            dt, dp = v - imu_track[0], v0 - imu_track[0]
            try:
                m2t = float(dt @ np.linalg.solve(imu_track[1] + cov, dt))
                m2p = float(dp @ np.linalg.solve(imu_track[1] + cov0, dp))
            except np.linalg.LinAlgError:
                m2t, m2p = float("inf"), 0.0
            if not (m2t <= st.track_gate_chi2 < m2p):
                return keep("prior_disagreement", n, m2, frac, spread)
            self.prior_counts["track_gate"] += 1
            fuse = False
        if fuse:  # directions the spectrum does not see (v_z of a planar scene) keep the prior
            try:
                i_ref = np.linalg.inv(cov)
                ax = st.fuse_prior_axes
                if len(ax) == 3:
                    i_pri = np.linalg.inv(cov0)
                else:   # the prior's marginal on those axes: the information of (v0, cov0) restricted to them
                    i_pri = np.zeros((3, 3))
                    i_pri[np.ix_(ax, ax)] = np.linalg.inv(cov0[np.ix_(ax, ax)])
                cov = np.linalg.inv(i_ref + i_pri)
                v = cov @ (i_ref @ v + i_pri @ v0)
                cov = 0.5 * (cov + cov.T)
            except np.linalg.LinAlgError:
                return keep("ill_conditioned", n, m2)
        self.counts[reason] += 1
        return RefineResult(v, cov, True, reason, n, m2, frac, spread, prior, picked)

    def rest_cell_share(self, dc: np.ndarray, x: np.ndarray, cache: dict | None = None) -> float:
        """Share of the occupied beam cells (fine azimuth bin, range bin ≥ ``min_range_bin``) whose zero-Doppler
        power is at least the strongest other Doppler bin's: ``dc (n_tx, n_rx, R)`` beamformed like ``x`` (the
        windowed virtual array; its wrap-0 beams are the ones the cells use, kept in ``cache``), both with a Hann
        window in range (the exact 3-tap kernel (−¼, ½, −¼) on the range bins; the first and last bin dropped).
        Occupied: the larger of the two ``rest_floor_db`` over the median beam power. At rest every static cell
        peaks at zero Doppler, and a mover only takes the cells it dominates (the energy ratio :meth:`dc_ratio` it
        takes whole); moving, only cells perpendicular to ``v`` do. Without the range window the range sidelobes
        (rectangular: −13 dB, falling as 1/k) of the zero-Doppler returns fixed to the radar light every range bin."""
        xd = self._dc_cells(dc).astype(np.complex64)
        cache = {} if cache is None else cache
        self._power(x, 0, cache)
        y = cache[0][0]                                                       # (D, J, R') wrap-0 beams
        yr = _range_hann(y)
        yd = self._steering(0) @ _range_hann(xd)                               # (J, R' − 2) zero-Doppler beams
        p_dc = yd.real ** 2 + yd.imag ** 2
        P = yr.real ** 2 + yr.imag ** 2
        p_max = P.max(axis=0)
        floor = 10 ** (self.settings.rest_floor_db / 10) * _median(P[::2, :, ::2].ravel())
        occ = np.maximum(p_dc, p_max) > floor                                 # an empty (all-zero) frame: none
        return float(np.mean(p_dc[occ] >= p_max[occ])) if occ.any() else 0.0

    def _dc_cells(self, dc: np.ndarray) -> np.ndarray:
        """The zero-Doppler content ``dc (n_tx, n_rx, R)`` at the occupied virtual-array cells ``(G, R')`` (range
        bins ≥ ``min_range_bin``), scaled like the virtual array's Hann centre tap; the shape is checked."""
        dc = np.asarray(dc)
        want = (self.radar.n_tx, self.radar.n_rx, self.cube_shape[3])
        if dc.shape != want:
            raise EstimationError(f"SpectralRefiner: field 'dc': expected {want}, found {dc.shape}")
        return dc[self.cell_tx, self.cell_rx, self.r0:] * (0.5 if self.settings.doppler_window else 1.0)

    def dc_ratio(self, dc: np.ndarray, x: np.ndarray) -> float:
        """Energy in the zero-Doppler bin over the energy in all other bins (range bins ≥ ``min_range_bin``):
        ``dc (n_tx, n_rx, R)`` is the range FFT of the chirp sum, ``x`` the (windowed) virtual array."""
        xd = self._dc_cells(dc)
        e_dc = float(np.sum(np.abs(xd) ** 2))
        return e_dc / max(float(np.sum(np.abs(x) ** 2)), 1e-30)


@dataclass(frozen=True)
class TrackSettings:
    """Settings of :class:`PriorTrack` (the tracked prior of the refined read-outs)."""

    accel_mps2: float = 10.0   #: acceleration bound a_max: the track's σ grows by a_max·Δt per axis
    max_age_s: float = 1.0     #: a track older than this is dropped (val: 0.5 → 1.0 s outdoor-fast x 1.14 → 0.91 m/s, 2 s same as 1)

    def __post_init__(self) -> None:
        if not (self.accel_mps2 > 0 and self.max_age_s > 0):
            raise ConfigError(f"TrackSettings: fields 'accel_mps2', 'max_age_s': expected > 0, found "
                              f"{self.accel_mps2}, {self.max_age_s}")


class PriorTrack:
    """The last accepted refined velocity of one trace, propagated as a prior for the next frame.

    Velocity is continuous: between frames ``Δt`` apart it changes by at most ``a_max·Δt``, so the track's
    prior is ``(v_last, Σ_last + (a_max·Δt)² I)``. :meth:`prior` gives it (or None) and resets the track, with
    the reason counted in :attr:`counts`, when the trace key changes (``trace_change``), time goes backwards
    (``time_backwards``) or the track is older than ``max_age_s`` (``too_old``). :meth:`accept` stores an
    accepted answer (refined, or at rest: that re-anchors it at v = 0). One instance per front end and trace;
    deterministic (no randomness, no wall clock).
    """

    def __init__(self, settings: TrackSettings | None = None) -> None:
        self.settings = settings or TrackSettings()
        self.key: object = None
        self.t_s: float | None = None
        self.v: np.ndarray | None = None
        self.cov: np.ndarray | None = None
        self.counts: Counter[str] = Counter()

    def reset(self, reason: str | None = None) -> None:
        """Forget the track (``reason`` counted when given)."""
        if reason is not None:
            self.counts[reason] += 1
        self.t_s, self.v, self.cov = None, None, None

    #: the last answer never anchors an interval (see :class:`unrio.velocity.imu_track.ImuTrack`)
    anchored = False
    #: ``track_source`` of :meth:`SpectralRefiner.refine` for this track
    source = "last"

    def prior(self, t_s: float, key: object = None, imu: object = None) -> tuple[np.ndarray, np.ndarray] | None:
        """The propagated prior ``(v (3,) m/s, cov (3, 3) (m/s)²)`` at time ``t_s`` of trace ``key``, or None
        (``imu`` is not used: the same call as :meth:`unrio.velocity.imu_track.ImuTrack.prior`)."""
        t_s = float(t_s)
        if key != self.key:
            self.reset("trace_change" if self.key is not None else None)
            self.key = key
            return None
        if self.t_s is None:
            return None
        dt = t_s - self.t_s
        if dt < 0:
            self.reset("time_backwards")
            return None
        if dt > self.settings.max_age_s:
            self.reset("too_old")
            return None
        self.counts["used"] += 1
        return self.v.copy(), self.cov + (self.settings.accel_mps2 * dt) ** 2 * np.eye(3)

    def accept(self, t_s: float, v: np.ndarray, cov: np.ndarray, key: object = None, at_rest: bool = False) -> None:
        """Store an accepted answer at ``t_s`` (the trace ``key`` must be the one :meth:`prior` last saw; ``at_rest``
        is not used: the same call as :meth:`unrio.velocity.imu_track.ImuTrack.accept`)."""
        if key != self.key:
            self.reset("trace_change" if self.key is not None else None)
            self.key = key
        v = np.asarray(v, dtype=np.float64).reshape(3)
        cov = np.asarray(cov, dtype=np.float64).reshape(3, 3)
        if np.isfinite(v).all() and np.isfinite(cov).all():
            self.t_s, self.v, self.cov = float(t_s), v.copy(), cov.copy()
