"""FMCW TDM-MIMO radar forward model: scene + trajectory (or one pose) → raw ADC frames (int16).

Beat-signal convention (common to every generator in unrio): a scatterer at range ``r`` (half the round-trip
path length at the chirp's start time, evaluated per chirp loop ``l`` and TX slot ``m``), apparent direction
``u`` (radar frame, the direction of the path's last leg), contributes to sample ``s`` of virtual element
``(a, e) = tx_pos + rx_pos``::

    A · exp(j [2π (f0 τ + S τ t_s) + π (a u_y − e u_z)]),   τ = 2r/c,  t_s = adc_start + s/fs,

chirp start ``t_frame + l·T_c + m·single_chirp_time``. Doppler, its aliasing and range migration therefore
come from the true path lengths of every chirp, not from a formula.

Synthesis (:func:`beat_signal`) is EXACT per chirp and TX slot: each chirp's fast-time signal is a sum of
complex tones ``exp(j2π ν s)`` with ``ν = S τ / fs`` (cycles per sample), evaluated as a type-1 non-uniform FFT
(exponential-of-semicircle kernel of width 5 on a 2× oversampled grid, deconvolved after one FFT per chirp
and channel; ≤ 3e-4 relative error). The tones are spread onto the grid by one real sparse matrix,
block-diagonal over (TX, loop), whose right-hand side carries the slow-time phases and channel weights, so the
cost is O(N · chirps · tx · kernel · rx) multiply-adds plus the FFTs, and there are no range-migration blocks
(the block model put Doppler sidebands ≈ −30 dB below every moving return).

Amplitude (radar equation): ``A = K · √(σ · ρ(incidence)) · G(θ, φ) / r²`` with the one-way power pattern
``G = cos(θ)^{q_az} · cos(φ)^{q_el}`` (−3 dB at ±``az_half_power_deg`` / ±``el_half_power_deg``).

Propagation: occlusion by ray casting; walls (and doors) pass a share of the power, so rooms behind them
return, attenuated (:meth:`~unrio.sim.world.Primitives.path_transmission`). First-order specular multipath
off large planes (walls, facades, floor, ceiling; :func:`mirror_planes`): for a scatterer ``q`` and a mirror
with images ``p'`` (radar) and ``q'`` (scatterer),

* radar → mirror → q → radar and the reverse: range ``(|q' − p| + |q − p|)/2``, apparent direction ``q`` resp.
  the specular point; Doppler from that path's rate — NOT the static-world Doppler of the direction seen;
* radar → mirror → q → mirror → radar: the image ``q'`` at ``|q' − p|`` (static-world consistent).

Amplitudes carry the material's specular reflection factor (:func:`~unrio.sim.world.specular_amplitude`:
``|Γ|`` from the power reflection coefficient, reduced by surface roughness), the scatterer's bistatic response
(corners retro-reflect; surfaces keep their diffuse part) and ``multipath_gain``.

Receiver (per trace, :class:`SimPhysics`): thermal noise with an IF-filter/ADC floor rising with range,
static TX→RX coupling tone + ADC DC offsets, per-channel gain/phase errors, per-channel I/Q imbalance,
LO phase noise (a slow-time phase jitter scaled by range: the range-correlation effect), int16 quantisation
with clipping. :func:`draw_physics` draws those parameters from documented ranges around the values
calibrated against real recordings (``benchmarks/RESULTS_realism.md``); :func:`nominal_physics` gives the
calibrated values themselves.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft
import scipy.sparse as sparse
from pydantic import BaseModel, ConfigDict, Field
from scipy.signal import lfilter

from unrio.errors import ConfigError
from unrio.radar.config import C_MPS, RadarConfig
from unrio.radar.iq import encode_iiqq
from unrio.sim.trajectory import Trajectory
from unrio.sim.world import MATERIAL_RF, Scene, reflectivity, specular_amplitude
from unrio.sim.world.scatterers import box_faces

#: primitive tags whose large faces act as specular mirrors
MIRROR_TAGS = ("wall", "facade", "door", "shelf", "car", "floor", "ceiling", "ground")


class RadarSimConfig(BaseModel):
    """Forward-model settings (ADC counts are int16 LSBs). The physical receiver/material values here are the
    calibrated NOMINAL ones; with ``randomize`` each trace draws its own around them (:func:`draw_physics`)."""

    model_config = ConfigDict(frozen=True)

    amplitude_scale: float = Field(4000.0, gt=0, description="counts for σ = 1 m² at 1 m on boresight")
    noise_std_counts: float = Field(22.0, ge=0, description="thermal noise at near range, per I and per Q")
    noise_floor_slope_db: float = Field(2.2, description="IF/ADC noise floor, far minus near range (dB)")
    max_scatterers: int = Field(800, ge=1, description="strongest visible scatterers kept per frame")
    preselect_factor: float = Field(1.6, ge=1)
    min_range_m: float = 0.15
    max_range_fraction: float = Field(0.95, gt=0, le=1, description="IF low-pass: drop beyond this × r_max")
    az_half_power_deg: float = 60.0
    el_half_power_deg: float = 30.0
    min_gain: float = 1e-3
    coupling_amplitude_counts: float = 1500.0
    coupling_range_m: float = 0.06
    dc_offset_counts: float = 25.0
    multipath: bool = True
    multipath_gain: float = Field(1.6, ge=0, description="scale on the specular-multipath amplitude (calibrated: "
                                  "the one-Γ model × 1.6 gives ≈ the real outlier share; unmodelled glass / metal)")
    n_ghosts: int = Field(200, ge=0, description="strongest static scatterers that get multipath images")
    max_mirrors: int = Field(10, ge=0, description="nearest mirror planes used per frame")
    max_ghost_paths: int = Field(250, ge=0, description="strongest multipath paths synthesised per frame")
    transmission: bool = Field(True, description="walls pass a share of the power (rooms behind them return)")
    occlusion: bool = True
    channel_gain_error_db: float = Field(1.1, ge=0, description="1σ fixed per-(tx, rx) gain error")
    channel_phase_error_deg: float = Field(7.0, ge=0, description="1σ fixed per-(tx, rx) phase error")
    iq_gain_imbalance_db: float = Field(0.02, ge=0, description="1σ per-channel I/Q gain imbalance")
    iq_phase_imbalance_deg: float = Field(0.15, ge=0, description="1σ per-channel I/Q phase imbalance")
    phase_noise_deg: float = Field(0.5, ge=0, description="rms slow-time LO phase jitter seen at 10 m")
    randomize: bool = Field(True, description="draw each trace's physics around these values (draw_physics)")


class SimPhysics(BaseModel):
    """The physical parameters of one trace (recorded in ``_sim/sim.json``). See :func:`draw_physics`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    noise_std_counts: float = Field(ge=0)
    noise_floor_slope_db: float
    channel_gain_error_db: float = Field(ge=0)
    channel_phase_error_deg: float = Field(ge=0)
    iq_gain_imbalance_db: float = Field(ge=0)
    iq_phase_imbalance_deg: float = Field(ge=0)
    phase_noise_deg: float = Field(ge=0)
    reflection_scale: float = Field(1.0, gt=0, description="× every material's power reflection coefficient")
    roughness_scale: float = Field(1.0, gt=0, description="× every material's rms roughness")
    transmission_scale: float = Field(1.0, ge=0, description="× every material's one-way power transmission")
    multipath_gain: float = Field(1.0, ge=0)
    az_half_power_deg: float = Field(gt=0, lt=90)
    el_half_power_deg: float = Field(gt=0, lt=90)
    clutter_density: float = Field(1.0, gt=0, le=1, description="share of the scene's static scatterers kept")
    rcs_offset_db: float = Field(0.0, description="added to every scatterer's RCS")


#: domain-randomisation ranges: (kind, low, high) around the nominal value (× for 'mul'/'logmul', + for 'add',
#: absolute for 'abs')
PHYSICS_RANGES: dict[str, tuple[str, float, float]] = {
    "noise_std_counts": ("logmul", 0.7, 1.4),  # CNR ±3 dB around the calibrated ~33 dB
    "noise_floor_slope_db": ("abs", 1.2, 3.0),  # real: +1.9…2.5 dB
    "channel_gain_error_db": ("mul", 0.7, 1.3),  # real residual 0.87 dB
    "channel_phase_error_deg": ("mul", 0.7, 1.3),  # real residual 6.1°
    "iq_gain_imbalance_db": ("mul", 0.25, 2.0),  # image rejection ≈ −51…−69 dBc (real frame: no image above −42 dB)
    "iq_phase_imbalance_deg": ("mul", 0.25, 1.5),
    "phase_noise_deg": ("mul", 0.3, 2.0),
    "reflection_scale": ("logmul", 0.6, 1.5),  # walls 5–12 % of the power
    "roughness_scale": ("logmul", 0.5, 2.0),
    "transmission_scale": ("abs", 0.5, 1.5),
    "multipath_gain": ("mul", 0.6, 1.4),
    "az_half_power_deg": ("add", -6.0, 6.0),  # datasheet pattern tolerance
    "el_half_power_deg": ("add", -4.0, 4.0),
    "clutter_density": ("abs", 0.8, 1.0),
    "rcs_offset_db": ("abs", -2.0, 2.0),
}


def nominal_physics(sim: RadarSimConfig | None = None) -> SimPhysics:
    """The calibrated physics of ``sim`` (defaults: :class:`RadarSimConfig`), with no randomisation."""
    sim = sim or RadarSimConfig()
    return SimPhysics(**{k: getattr(sim, k) for k in SimPhysics.model_fields if hasattr(sim, k)})


def draw_physics(rng: np.random.Generator, sim: RadarSimConfig | None = None) -> SimPhysics:
    """Draw one trace's physics from :data:`PHYSICS_RANGES` around ``nominal_physics(sim)`` (uniform draws;
    log-uniform for 'logmul'). Models trained on the simulator then cannot rely on one fixed setting."""
    base = nominal_physics(sim).model_dump()
    out = {}
    for key, (kind, lo, hi) in PHYSICS_RANGES.items():
        u = float(rng.uniform(0.0, 1.0))
        if kind == "logmul":
            out[key] = base[key] * float(np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))))
        elif kind == "mul":
            out[key] = base[key] * (lo + u * (hi - lo))
        elif kind == "add":
            out[key] = base[key] + lo + u * (hi - lo)
        else:
            out[key] = lo + u * (hi - lo)
    return SimPhysics(**out)


def antenna_gain(u: np.ndarray, sim: RadarSimConfig | SimPhysics) -> np.ndarray:
    """One-way power gain ``G(u)`` for unit directions ``u (…, 3)`` in the radar frame (0 behind)."""
    q_az = np.log(0.5) / np.log(np.cos(np.deg2rad(sim.az_half_power_deg)))
    q_el = np.log(0.5) / np.log(np.cos(np.deg2rad(sim.el_half_power_deg)))
    ux = u[..., 0]
    cos_az = ux / np.maximum(np.hypot(ux, u[..., 1]), 1e-12)
    cos_el = np.sqrt(np.clip(1 - u[..., 2] ** 2, 0, 1))
    return np.where(ux > 0, np.clip(cos_az, 0, 1) ** q_az * cos_el**q_el, 0.0)


def _cis(cycles: np.ndarray) -> np.ndarray:
    """``exp(j 2π cycles)`` as complex64, reducing the (float64) argument mod 1 first for precision."""
    ph = (2 * np.pi * (cycles - np.floor(cycles))).astype(np.float32)
    out = np.empty(ph.shape, np.complex64)
    out.real = np.cos(ph)
    out.imag = np.sin(ph)
    return out


def chirp_times(cfg: RadarConfig, t_frame_start: float) -> np.ndarray:
    """``(chirp_loops, n_tx)`` chirp start times, indexed by the PHYSICAL tx (the IQ tx axis)."""
    loops = np.arange(cfg.chirp_loops)
    return t_frame_start + loops[:, None] * cfg.chirp_period_s + cfg.tx_slot[None, :] * cfg.single_chirp_time_s


# ---- exact synthesis: type-1 non-uniform FFT per chirp --------------------------------------------------
_NUFFT_W = 5  # kernel width (grid points): ≤ 3e-4 relative error (−70 dB)
_NUFFT_SIGMA = 2  # grid oversampling
_NUFFT_BETA = 2.30 * _NUFFT_W


def _es_kernel(z: np.ndarray) -> np.ndarray:
    """Exponential-of-semicircle kernel ``exp(β(√(1 − z²) − 1))`` on ``|z| ≤ 1`` (Barnett et al., FINUFFT)."""
    return np.exp(_NUFFT_BETA * (np.sqrt(np.clip(1.0 - z * z, 0.0, None)) - 1.0))


@functools.lru_cache(maxsize=1)
def _kernel_table(n: int = 1 << 15) -> np.ndarray:
    """Kernel samples ``(n, W)`` at offsets ``frac − W/2 + k`` for ``frac`` on a uniform grid over [0, 1]."""
    frac = np.linspace(0.0, 1.0, n)[:, None]
    off = frac - _NUFFT_W / 2 + np.arange(_NUFFT_W)[None]
    return _es_kernel(off * (2.0 / _NUFFT_W)).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _deapodisation(n_samples: int) -> np.ndarray:
    """``1 / ψ̂(s')`` for centred sample indices ``s' = −S/2 … S/2 − 1`` (Gauss–Legendre quadrature of the
    kernel's Fourier transform on the oversampled grid)."""
    g = _NUFFT_SIGMA * n_samples
    x, w = np.polynomial.legendre.leggauss(64)
    half = _NUFFT_W / 2
    xs = half * x
    s = np.arange(n_samples) - n_samples // 2
    psi = (w[:, None] * half * _es_kernel(x)[:, None] * np.cos(2 * np.pi * xs[:, None] * s[None] / g)).sum(0)
    return (1.0 / psi).astype(np.float32)


def beat_signal(cfg: RadarConfig, ranges_m: np.ndarray, dirs: np.ndarray, amps: np.ndarray,
                channel_gain: np.ndarray | None = None, *, phase_cycles: np.ndarray | None = None) -> np.ndarray:
    """Noise-free complex IQ ``(chirp, tx, rx, sample)`` (complex64) of N point scatterers, exact per chirp.

    ``ranges_m (chirp_loops, n_tx, N)``: half path length at each chirp's start (physical tx index);
    ``dirs (N, 3)`` unit apparent directions in the radar frame; ``amps (N,)`` real or complex amplitudes
    (ADC counts); ``channel_gain (tx, rx)`` optional fixed complex gain per virtual channel;
    ``phase_cycles (chirp_loops, n_tx, N)`` optional extra slow-time phase (cycles; phase noise).
    """
    L, T, R, S = cfg.iq_shape
    N = dirs.shape[0]
    if N == 0:
        return np.zeros(cfg.iq_shape, np.complex64)
    tau = 2.0 * np.asarray(ranges_m, np.float64) / C_MPS  # (L, T, N)
    vp = cfg.antenna.virtual_positions()  # (T, R, 2) (az, el) in λ/2 units
    ant = 0.5 * (vp[..., 0, None] * dirs[None, None, :, 1] - vp[..., 1, None] * dirs[None, None, :, 2])
    wa = _cis(ant) * np.asarray(amps).astype(np.complex64)[None, None, :]  # (T, R, N)
    if channel_gain is not None:
        wa *= np.asarray(channel_gain, np.complex64)[:, :, None]
    slope = cfg.frequency_slope_hz_per_s
    tau = np.ascontiguousarray(tau.transpose(1, 2, 0))  # (T, N, L): column-major order of the spreading matrix
    nu = slope * tau / cfg.adc_sample_rate_hz  # cycles per sample
    # phase of sample s = s' + S/2:  f0 τ + S τ adc_start + ν S/2 + ν s'  (one product: all terms ∝ τ)
    cyc = tau * (cfg.start_frequency_hz + slope * cfg.adc_start_time_s + slope / cfg.adc_sample_rate_hz * (S // 2))
    if phase_cycles is not None:
        cyc = cyc + np.asarray(phase_cycles).transpose(1, 2, 0)
    slow = _cis(cyc)  # (T, N, L)
    G = _NUFFT_SIGMA * S
    W = _NUFFT_W
    Ge = G + 2 * W  # grid with W guard points on each side, folded back after spreading (periodic grid)
    x0 = (nu - np.floor(nu)) * G  # grid position in [0, G)
    g0 = np.floor(x0 - W / 2)  # first grid point of the kernel support − 1
    tab = _kernel_table()
    ti = ((g0 + 1 - x0 + W / 2) * (tab.shape[0] - 1) + 0.5).astype(np.int32)  # offset ∈ (0, 1] → table row
    kern = np.take(tab, ti, axis=0)  # (T, N, L, W) float32 kernel samples
    rows = (g0.astype(np.int32) + (W + 1) + np.arange(T * L, dtype=np.int32).reshape(T, 1, L) * Ge)[..., None] \
        + np.arange(W, dtype=np.int32)
    # one real spreading matrix, block-diagonal over (TX, loop): rows (tx, loop, grid), columns (tx, scatterer,
    # loop); the complex slow-time phase and the per-channel weights form its right-hand side
    rhs = (slow[..., None] * wa.transpose(0, 2, 1)[:, :, None, :]).reshape(T * N * L, R)  # (T, N, L, R)
    indptr = np.arange(T * N * L + 1, dtype=np.int32) * W
    mat = sparse.csc_matrix((kern.reshape(-1), rows.reshape(-1), indptr), shape=(T * L * Ge, T * N * L))
    # real matrix × complex columns as float32 (re, im interleaved), viewed back as complex64
    ext = (mat @ rhs.view(np.float32)).view(np.complex64).reshape(T, L, Ge, R)
    grid = ext[:, :, W:W + G].copy()
    grid[:, :, :W] += ext[:, :, W + G:]
    grid[:, :, G - W:] += ext[:, :, :W]
    full = sfft.ifft(grid, axis=2, overwrite_x=True, workers=1)  # Σ_g u_g e^{+j2π g s'/G} / G
    half = S // 2
    deap = (_deapodisation(S) * np.float32(G))[:, None]
    out = np.empty((L, T, R, S), np.complex64)
    out[..., :half] = (full[:, :, G - half:] * deap[:half]).transpose(1, 0, 3, 2)
    out[..., half:] = (full[:, :, : S - half] * deap[half:]).transpose(1, 0, 3, 2)
    return out


def coupling_signal(cfg: RadarConfig, sim: RadarSimConfig, rng: np.random.Generator) -> np.ndarray:
    """Static TX→RX coupling tone at ``coupling_range_m`` plus per-RX DC offsets, ``(tx, rx, sample)``."""
    _, T, R, S = cfg.iq_shape
    tau = 2 * sim.coupling_range_m / C_MPS
    t_s = cfg.adc_start_time_s + np.arange(S) / cfg.adc_sample_rate_hz
    tone = np.exp(2j * np.pi * cfg.frequency_slope_hz_per_s * tau * t_s)
    amp = sim.coupling_amplitude_counts * rng.uniform(0.6, 1.0, (T, R)) * np.exp(1j * rng.uniform(0, 2 * np.pi, (T, R)))
    dc = sim.dc_offset_counts * (rng.normal(0, 1, R) + 1j * rng.normal(0, 1, R))
    return (amp[..., None] * tone[None, None] + dc[None, :, None]).astype(np.complex64)


@dataclass
class RadarPose:
    """Radar pose/velocity in the world at given times (from the body trajectory and the extrinsic)."""

    p: np.ndarray  # (K, 3)
    R: np.ndarray  # (K, 3, 3) R_world_radar
    v: np.ndarray  # (K, 3) world
    a: np.ndarray  # (K, 3) world
    w: np.ndarray  # (K, 3) radar frame


def radar_positions(traj: Trajectory, T_body_radar: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Radar positions ``(K, 3)`` in the world at times ``t`` (position part of :func:`radar_pose`)."""
    t = np.atleast_1d(np.asarray(t, float))
    return traj.position(t) + np.einsum("nij,j->ni", traj.rotation(t), T_body_radar[:3, 3])


def radar_pose(traj: Trajectory, T_body_radar: np.ndarray, t: np.ndarray) -> RadarPose:
    """Radar pose from the body trajectory: ``p_wr = p_wb + R_wb p_br``, rigid-body velocity/acceleration."""
    t = np.atleast_1d(np.asarray(t, float))
    R_wb = traj.rotation(t)
    p_br, R_br = T_body_radar[:3, 3], T_body_radar[:3, :3]
    w_b = traj.angular_velocity(t)
    al_b = traj.angular_acceleration(t)
    lever = np.einsum("nij,j->ni", R_wb, p_br)
    p = traj.position(t) + lever
    v = traj.velocity(t) + np.einsum("nij,nj->ni", R_wb, np.cross(w_b, p_br))
    a_body = np.cross(al_b, p_br) + np.cross(w_b, np.cross(w_b, p_br))
    a = traj.acceleration(t) + np.einsum("nij,nj->ni", R_wb, a_body)
    return RadarPose(p=p, R=R_wb @ R_br, v=v, a=a, w=w_b @ R_br)


@dataclass
class MirrorPlanes:
    """Specular mirrors of a scene: a point ``c (M,3)`` and unit normal ``n (M,3)`` per plane, in-plane unit axes
    ``e1, e2 (M,3)`` with half extents ``h1, h2 (M,)`` (inf = unbounded), power reflection coefficient
    ``reflection_power (M,)`` and rms roughness ``roughness_m (M,)``."""

    c: np.ndarray
    n: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    h1: np.ndarray
    h2: np.ndarray
    reflection_power: np.ndarray
    roughness_m: np.ndarray

    @property
    def size(self) -> int:
        return int(self.c.shape[0])


def mirror_planes(scene: Scene, min_area_m2: float = 1.0) -> MirrorPlanes:
    """The large flat faces of the scene's static primitives that act as mirrors: vertical faces of boxes
    tagged in :data:`MIRROR_TAGS` with area ≥ ``min_area_m2`` (both sides of a wall), and the horizontal planes."""
    rows = []
    pr = scene.prims
    for c, h, yaw, tag in zip(pr.box_c, pr.box_h, pr.box_yaw, pr.box_tag, strict=True):
        if tag not in MIRROR_TAGS:
            continue
        for o, e1, e2, n in box_faces(c, np.asarray(h, float), yaw):
            l1, l2 = np.linalg.norm(e1), np.linalg.norm(e2)
            if abs(n[2]) > 0.5 or l1 * l2 < min_area_m2 or min(l1, l2) < 0.5:
                continue
            rows.append((o + 0.5 * (e1 + e2), n, e1 / l1, e2 / l2, l1 / 2, l2 / 2, *MATERIAL_RF[tag][:2]))
    for z, tag in zip(pr.plane_z, pr.plane_tag, strict=True):
        if tag not in MIRROR_TAGS:
            continue
        n = np.array([0.0, 0.0, 1.0]) if tag in ("floor", "ground") else np.array([0.0, 0.0, -1.0])
        rows.append((np.array([0.0, 0.0, z]), n, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.inf, np.inf,
                     *MATERIAL_RF[tag][:2]))
    if not rows:
        z3 = np.zeros((0, 3))
        return MirrorPlanes(z3, z3, z3, z3, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    cols = list(zip(*rows, strict=True))
    return MirrorPlanes(*(np.asarray(c, float) for c in cols))


class RadarSimulator:
    """Per-frame radar synthesis for one trace (owns the fixed receiver errors and the noise bank).

    ``traj`` may be None when frames are made from given poses (:meth:`frame_at_pose`). ``physics``: the
    trace's physical parameters (default ``nominal_physics(sim)``)."""

    def __init__(self, cfg: RadarConfig, sim: RadarSimConfig, scene: Scene, traj: Trajectory | None,
                 T_body_radar: np.ndarray, seed: int, *, physics: SimPhysics | None = None):
        self.cfg, self.sim, self.scene, self.traj = cfg, sim, scene, traj
        self.physics = ph = physics or nominal_physics(sim)
        self.T_body_radar = np.asarray(T_body_radar, float)
        self.seed = int(seed)
        crng = np.random.default_rng([self.seed & 0xFFFFFFFF, 77])
        self.coupling = coupling_signal(cfg, sim, crng)
        T, R = cfg.n_tx, cfg.n_rx
        self.channel_gain = (10 ** (crng.normal(0, ph.channel_gain_error_db, (T, R)) / 20)
                             * np.exp(1j * np.deg2rad(crng.normal(0, ph.channel_phase_error_deg, (T, R)))))
        # I/Q imbalance per channel: x → μ x + ν x*, μ = (1 + g e^{−jφ})/2, ν = (1 − g e^{jφ})/2
        g = 10 ** (crng.normal(0, ph.iq_gain_imbalance_db, (T, R)) / 20)
        phi = np.deg2rad(crng.normal(0, ph.iq_phase_imbalance_deg, (T, R)))
        self.iq_mu = ((1 + g * np.exp(-1j * phi)) / 2).astype(np.complex64)[..., None]
        self.iq_nu = ((1 - g * np.exp(1j * phi)) / 2).astype(np.complex64)[..., None]
        # clutter density: a fixed random subset of the static scatterers; RCS offset
        sc = scene.scatterers
        self._keep = crng.random(sc.n) < ph.clutter_density
        self._rcs = sc.rcs_m2 * 10 ** (ph.rcs_offset_db / 10)
        # RF properties per box (transmission) and the mirror planes
        tr = np.array([MATERIAL_RF.get(t, (0, 0, 0))[2] for t in scene.prims.box_tag]) * ph.transmission_scale
        self._box_transmission = np.clip(tr, 0.0, 1.0) if sim.transmission else np.zeros(len(tr))
        self.mirrors = mirror_planes(scene)
        # thermal-noise bank: 4 frames of complex Gaussian noise, coloured along fast time (floor rising by
        # noise_floor_slope_db from the first to the last range bin); each frame reads it at a random
        # chirp-aligned offset with a random unit phase
        L, _, _, S = cfg.iq_shape
        n = int(np.prod(cfg.iq_shape))
        bank = np.random.default_rng([self.seed & 0xFFFFFFFF, 78]).standard_normal((4 * n, 2), dtype=np.float32)
        bank = bank.view(np.complex64)[:, 0].reshape(-1, S)
        shape_db = ph.noise_floor_slope_db * np.arange(S) / (S - 1)
        bank = sfft.ifft(sfft.fft(bank, axis=-1) * (10 ** (shape_db / 20)).astype(np.float32), axis=-1)
        bank = bank.reshape(-1).astype(np.complex64)
        self._noise = np.concatenate([bank, bank[:n]]) * np.float32(ph.noise_std_counts)

    @property
    def active_time_s(self) -> float:
        return self.cfg.chirp_loops * self.cfg.chirp_period_s

    def frame_start(self, t_mid: float) -> float:
        return t_mid - 0.5 * self.active_time_s

    def select(self, t_mid: float) -> dict[str, np.ndarray]:
        """Paths of the frame centred at ``t_mid`` along the trajectory (see :meth:`select_at`)."""
        if self.traj is None:
            raise ConfigError("RadarSimulator.select: this simulator has no trajectory (traj=None); use "
                              "select_at / frame_at_pose with a given pose")
        tc = chirp_times(self.cfg, self.frame_start(t_mid))
        p_c = radar_positions(self.traj, self.T_body_radar, tc.ravel())
        pose_m = radar_pose(self.traj, self.T_body_radar, np.array([t_mid]))
        return self.select_at(t_mid, pose_m.p[0], pose_m.R[0], p_c)

    def select_at(self, t_mid: float, p_m: np.ndarray, R_m: np.ndarray, p_c: np.ndarray) -> dict[str, np.ndarray]:
        """Visible paths of one frame: radar at ``p_m`` / ``R_world_radar = R_m`` at the frame centre and at
        ``p_c (chirps·tx, 3)`` at each chirp start. Returns per-chirp half path lengths ``ranges (L, T, n)``,
        apparent radar-frame directions, amplitudes and flags (``dynamic``, ``ghost`` = multipath,
        ``through_wall``). The cull: range window, antenna lobe, facing surfaces, strongest
        ``preselect_factor × max_scatterers`` ray-cast for occlusion / wall transmission, strongest
        ``max_scatterers`` kept; then multipath images of the strongest ``n_ghosts`` static ones."""
        cfg, sim, ph, scene = self.cfg, self.sim, self.physics, self.scene
        L, T = cfg.chirp_loops, cfg.n_tx
        tc = chirp_times(cfg, self.frame_start(t_mid))  # (L, T)
        r_max = sim.max_range_fraction * cfg.max_range_m

        sc = scene.scatterers
        dyn_pos_all, dyn_nrm, dyn_rcs, dyn_corner = scene.dynamic_scatterers(np.concatenate([[t_mid], tc.ravel()]))
        pos_mid = np.concatenate([sc.pos, dyn_pos_all[0]])
        nrm = np.concatenate([sc.normal, dyn_nrm])
        rcs = np.concatenate([self._rcs, dyn_rcs])
        corner = np.concatenate([sc.corner, dyn_corner])
        n_static = sc.n
        d = pos_mid - p_m
        r = np.linalg.norm(d, axis=1)
        keep = (r > sim.min_range_m) & (r < r_max)
        keep[:n_static] &= self._keep
        idx = np.nonzero(keep)[0]
        u_w = d[idx] / r[idx, None]
        u_r = u_w @ R_m
        g = antenna_gain(u_r, ph)
        n_i = nrm[idx]
        iso = ~np.any(n_i != 0, axis=1)
        cos_inc = -np.einsum("ij,ij->i", u_w, n_i)
        rho = np.where(iso, 1.0, reflectivity(cos_inc, corner[idx]))
        amp = sim.amplitude_scale * np.sqrt(rcs[idx] * rho) * g / r[idx] ** 2
        ok = (g > sim.min_gain) & (amp > 0)
        idx, u_w, u_r, amp, g = idx[ok], u_w[ok], u_r[ok], amp[ok], g[ok]
        n_pre = int(sim.preselect_factor * sim.max_scatterers)
        if idx.size > n_pre:
            top = np.argpartition(-amp, n_pre)[:n_pre]
            idx, u_w, u_r, amp, g = idx[top], u_w[top], u_r[top], amp[top], g[top]
        is_dyn = idx >= n_static
        through = np.zeros(idx.size, bool)
        if sim.occlusion and idx.size:
            # static scatterers: anything nearer along the ray occludes (people in front of walls included);
            # walls pass part of the power. Dynamic ones sit inside their own body primitive, so only static
            # geometry occludes them.
            tol = np.where(corner[idx], 0.08, 0.03)
            vis = np.ones(idx.size)
            st = ~is_dyn
            if st.any():
                prims, _, _ = scene.primitives_at(t_mid)
                box_amp = np.concatenate([self._box_transmission, np.zeros(len(prims.box_tag) - len(self._box_transmission))])
                vis[st] = prims.path_transmission(p_m, u_w[st], r[idx[st]], box_amp, tol[st])
            if is_dyn.any():
                t_hit, _ = scene.prims.raycast(p_m, u_w[is_dyn], max_t=r_max)
                vis[is_dyn] = ~(t_hit < r[idx[is_dyn]] - tol[is_dyn])
            through = (vis > 0) & (vis < 1)
            amp = amp * vis
            m = vis > 0
            idx, u_w, u_r, amp, g, is_dyn, through = idx[m], u_w[m], u_r[m], amp[m], g[m], is_dyn[m], through[m]
        if idx.size > sim.max_scatterers:
            top = np.argpartition(-amp, sim.max_scatterers)[:sim.max_scatterers]
            idx, u_w, u_r, amp, g, is_dyn, through = (idx[top], u_w[top], u_r[top], amp[top], g[top], is_dyn[top],
                                                     through[top])
        q_mid = pos_mid[idx]
        n_direct = idx.size
        # per-chirp distances of the direct paths (and of the mirror images below), relative to the frame
        # centre: |q − p(t)|² expanded — exact in float64 and one small GEMM for static points
        pc = p_c - p_m  # (L·T, 3)
        extra_pts = np.zeros((0, 3))
        ghost_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        if sim.multipath and ph.multipath_gain > 0 and self.mirrors.size and n_direct and sim.n_ghosts:
            extra_pts, ghost_rows = self._multipath(p_m, R_m, q_mid, u_w, amp, g, ~is_dyn & ~through, r_max,
                                                    nrm[idx], corner[idx])
        pts = np.concatenate([q_mid, extra_pts]) - p_m
        r2 = (pts**2).sum(-1)[None] - 2 * pc @ pts.T + (pc**2).sum(-1)[:, None]
        if is_dyn.any():
            qd = dyn_pos_all[1:][:, idx[is_dyn] - n_static] - p_m  # (L·T, n_dyn, 3)
            r2[:, np.nonzero(is_dyn)[0]] = ((qd - pc[:, None, :]) ** 2).sum(-1)
        dist = np.sqrt(np.maximum(r2, 0.0))  # (L·T, n_direct + n_images)
        ranges = [dist[:, :n_direct]]
        dirs, amps = [u_r], [amp]
        n_g = 0
        for src, img, kind, u_g, a_g in ghost_rows:
            rr = dist[:, n_direct + img]
            ranges.append(0.5 * (dist[:, src] + rr) if kind == "single" else rr)
            dirs.append(u_g)
            amps.append(a_g)
            n_g += a_g.size
        ranges_all = np.concatenate(ranges, axis=1).reshape(L, T, -1)
        ghost = np.concatenate([np.zeros(n_direct, bool), np.ones(n_g, bool)])
        return {"ranges": ranges_all, "dirs": np.concatenate(dirs), "amps": np.concatenate(amps),
                "dynamic": np.concatenate([is_dyn, np.zeros(n_g, bool)]), "ghost": ghost,
                "through_wall": np.concatenate([through, np.zeros(n_g, bool)]),
                "index": np.concatenate([idx] + [idx[row[0]] for row in ghost_rows]), "pos": q_mid}

    def _multipath(self, p: np.ndarray, R_m: np.ndarray, q_all: np.ndarray, u_w_all: np.ndarray,
                   amp_all: np.ndarray, g_all: np.ndarray, eligible: np.ndarray, r_max: float,
                   normal_all: np.ndarray, corner_all: np.ndarray):
        """First-order specular paths of the strongest eligible direct returns (see the module doc). Returns
        the mirror images ``q'`` (to be ranged per chirp) and rows ``(source index, image index, kind,
        apparent radar-frame directions, amplitudes)`` with kind 'single' (half-path (|q−p| + |q'−p|)/2) or
        'double' (|q'−p|)."""
        sim, ph, mir = self.sim, self.physics, self.mirrors
        cand = np.nonzero(eligible)[0]
        cand = cand[np.argsort(-amp_all[cand])][: sim.n_ghosts]
        if cand.size == 0:
            return np.zeros((0, 3)), []
        # nearest mirrors in front of the radar (finite faces: distance to the face rectangle)
        rel = p - mir.c
        s_p = np.einsum("mj,mj->m", rel, mir.n)
        a1 = np.clip(np.einsum("mj,mj->m", rel, mir.e1), -mir.h1, mir.h1)
        a2 = np.clip(np.einsum("mj,mj->m", rel, mir.e2), -mir.h2, mir.h2)
        a1 = np.where(np.isfinite(a1), a1, 0.0)
        a2 = np.where(np.isfinite(a2), a2, 0.0)
        near = mir.c + a1[:, None] * mir.e1 + a2[:, None] * mir.e2
        d_face = np.where(np.isinf(mir.h1), s_p, np.linalg.norm(p - near, axis=1))
        ok_m = (s_p > 0.05) & (d_face < r_max)
        mi = np.nonzero(ok_m)[0]
        mi = mi[np.argsort(d_face[mi])][: sim.max_mirrors]
        if mi.size == 0:
            return np.zeros((0, 3)), []
        q = q_all[cand]  # (K, 3)
        nm, cm = mir.n[mi], mir.c[mi]  # (M, 3)
        sp = s_p[mi]  # (M,)
        sq = np.einsum("kmj,mj->km", q[:, None, :] - cm[None], nm)  # (K, M)
        img = q[:, None, :] - 2 * sq[..., None] * nm[None]  # (K, M, 3) mirror image q'
        f = sp[None] / np.maximum(sp[None] + sq, 1e-9)
        p_img = p - 2 * sp[:, None] * nm  # (M, 3)
        x = p_img[None] + f[..., None] * (q[:, None, :] - p_img[None])  # specular point
        dx = x - cm[None]
        inside = (np.abs(np.einsum("kmj,mj->km", dx, mir.e1[mi])) <= mir.h1[mi][None]) & \
                 (np.abs(np.einsum("kmj,mj->km", dx, mir.e2[mi])) <= mir.h2[mi][None])
        valid = (sq > 0.02) & inside
        kk, mm = np.nonzero(valid)
        if kk.size == 0:
            return np.zeros((0, 3)), []
        xs, qi = x[kk, mm], img[kk, mm]
        d_x = xs - p
        r_x = np.linalg.norm(d_x, axis=1)
        u_xw = d_x / r_x[:, None]
        r_img = np.linalg.norm(qi - p, axis=1)
        inr = 0.5 * (r_img + np.linalg.norm(q[kk] - p, axis=1)) < r_max  # the image must be in range
        kk, mm, u_xw, r_x, r_img, qi = kk[inr], mm[inr], u_xw[inr], r_x[inr], r_img[inr], qi[inr]
        if kk.size == 0:
            return np.zeros((0, 3)), []
        cos_i = sp[mm] / r_x
        gam = specular_amplitude(mir.reflection_power[mi][mm] * ph.reflection_scale,
                                 mir.roughness_m[mi][mm] * ph.roughness_scale, cos_i, self.cfg.wavelength_m)
        u_xr = u_xw @ R_m
        g_x = antenna_gain(u_xr, ph)
        src = cand[kk]
        r_q = np.linalg.norm(q[kk] - p, axis=1)
        g_q = np.maximum(g_all[src], 1e-9)
        # bistatic response of the scatterer for the single-bounce paths (lit from the image p', seen from p):
        # corner reflectors retro-reflect (narrow in the bistatic angle β); surfaces keep only their diffuse
        # part ∝ cos θ_in · cos θ_out instead of the monostatic cos² + specular lobe
        u_qp = -u_w_all[src]  # scatterer → radar
        d_qi = p_img[mm] - q[kk]
        u_qi = d_qi / np.linalg.norm(d_qi, axis=1, keepdims=True)  # scatterer → radar image
        beta = np.arccos(np.clip(np.einsum("ij,ij->i", u_qp, u_qi), -1.0, 1.0))
        n_s = normal_all[src]
        iso = ~np.any(n_s != 0, axis=1)
        c_out = np.clip(np.einsum("ij,ij->i", u_qp, n_s), 0.0, 1.0)
        c_in = np.clip(np.einsum("ij,ij->i", u_qi, n_s), 0.0, 1.0)
        rho_mono = np.maximum(reflectivity(c_out, corner_all[src]), 1e-12)
        bi = np.where(corner_all[src], np.exp(-(beta / np.deg2rad(15.0)) ** 2),
                      np.where(iso, 1.0, np.sqrt(c_in * c_out / rho_mono)))
        a0 = amp_all[src] * ph.multipath_gain
        a_single = a0 * bi * gam * np.sqrt(g_x / g_q) * r_q / r_img
        a_double = a0 * gam**2 * (g_x / g_q) * (r_q / r_img) ** 2
        floor_amp = 0.003 * ph.noise_std_counts  # < 3 dB SNR after full coherent integration: not worth it
        # the radar must see the specular point (nothing nearer on that ray): ray-cast only the pairs that can
        # hold one of the strongest max_ghost_paths paths
        strong = np.nonzero((np.maximum(a_single, a_double) > floor_amp) & (g_x > sim.min_gain))[0]
        if strong.size > sim.max_ghost_paths:
            strong = strong[np.argpartition(-a_single[strong], sim.max_ghost_paths - 1)[:sim.max_ghost_paths]]
        vis = np.zeros(kk.size, bool)
        if strong.size:
            t_hit, _ = self.scene.prims.raycast(p, u_xw[strong], max_t=r_max + 1.0)
            vis[strong] = t_hit >= r_x[strong] - 0.05
        a_single, a_double = np.where(vis, a_single, 0.0), np.where(vis, a_double, 0.0)
        n_img = np.arange(kk.size)
        # the strongest max_ghost_paths of the three path kinds (amplitudes above floor_amp)
        a_all = np.concatenate([a_single, a_single, a_double])
        a_all = np.where((a_all > floor_amp) & np.tile(g_x > sim.min_gain, 3), a_all, 0.0)
        keep = np.zeros(a_all.size, bool)
        n_keep = min(sim.max_ghost_paths, int((a_all > 0).sum()))
        if n_keep:
            keep[np.argpartition(-a_all, n_keep - 1)[:n_keep]] = True
        rows = []
        for j, (kind, u_g, a_g) in enumerate((("single", u_w_all[src] @ R_m, a_single), ("single", u_xr, a_single),
                                              ("double", u_xr, a_double))):
            m = keep[j * kk.size:(j + 1) * kk.size]
            if m.any():
                rows.append((src[m], n_img[m], kind, u_g[m], a_g[m]))
        return qi, rows

    def frame(self, t_mid: float, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        """One frame centred at ``t_mid`` along the trajectory: int16 IIQQ ``[chirp, tx, rx, 2·sample]`` and a
        small info dict."""
        return self._synthesise(self.select(t_mid), rng)

    def frame_at_pose(self, t_mid: float, p_world_radar: np.ndarray, R_world_radar: np.ndarray,
                      v_world_radar: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        """One frame for a given radar pose and world velocity at the frame centre (constant velocity over
        the frame's chirps; dynamic objects at their own motion at ``t_mid``). Same outputs as :meth:`frame`."""
        tc = chirp_times(self.cfg, self.frame_start(t_mid)).ravel()
        p = np.asarray(p_world_radar, float)
        p_c = p[None] + (tc - t_mid)[:, None] * np.asarray(v_world_radar, float)[None]
        return self._synthesise(self.select_at(t_mid, p, np.asarray(R_world_radar, float), p_c), rng)

    def _synthesise(self, sel: dict[str, np.ndarray], rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        cfg, ph = self.cfg, self.physics
        L, T = cfg.chirp_loops, cfg.n_tx
        phase = None
        if ph.phase_noise_deg > 0 and sel["amps"].size:
            # LO phase jitter per chirp (low-pass AR(1)), seen ∝ range (range-correlation effect)
            a = 0.98  # close-in skirt: correlated over ≈ 50 chirps, i.e. within a few Doppler bins of each return
            jit = lfilter([np.sqrt(1 - a * a)], [1.0, -a], rng.standard_normal(L * T))
            r_mid = sel["ranges"][L // 2, 0]
            phase = (np.deg2rad(ph.phase_noise_deg) / (2 * np.pi)) * jit.reshape(L, T)[..., None] * (r_mid / 10.0)
        x = beat_signal(cfg, sel["ranges"], sel["dirs"], sel["amps"], self.channel_gain, phase_cycles=phase)
        x += self.coupling[None]
        if ph.noise_std_counts > 0:
            n = x.size
            S = cfg.samples_per_chirp
            off = S * int(rng.integers(0, 4 * n // S))
            rot = np.complex64(np.exp(1j * rng.uniform(0, 2 * np.pi)))
            x += (self._noise[off:off + n] * rot).reshape(x.shape)
        x = self.iq_mu * x + self.iq_nu * np.conj(x)
        flat = x.view(np.float32)
        peak = float(max(flat.max(), -flat.min()))
        clipped = float(np.mean(np.abs(flat) > 32767)) if peak > 32767 else 0.0
        info = {"n_scatterers": int(sel["amps"].size), "n_dynamic": int(sel["dynamic"].sum()),
                "n_ghosts": int(sel["ghost"].sum()), "n_through_wall": int(sel["through_wall"].sum()),
                "clipped_fraction": clipped, "peak_counts": peak}
        return encode_iiqq(x), info


def simulate_frame(cfg: RadarConfig, scene: Scene, *, p_world_radar: np.ndarray, R_world_radar: np.ndarray,
                   v_world_radar: np.ndarray, t_s: float = 0.0, physics: SimPhysics | None = None,
                   sim: RadarSimConfig | None = None, seed: int = 0,
                   rng: np.random.Generator | None = None) -> tuple[np.ndarray, dict]:
    """One int16 IIQQ frame of ``scene`` seen from a given radar pose and world velocity (a convenience over
    :meth:`RadarSimulator.frame_at_pose`; build one :class:`RadarSimulator` per scene when making many frames)."""
    sim = sim or RadarSimConfig()
    rs = RadarSimulator(cfg, sim, scene, None, np.eye(4), seed, physics=physics)
    return rs.frame_at_pose(t_s, p_world_radar, R_world_radar, v_world_radar,
                            rng if rng is not None else np.random.default_rng(seed))
