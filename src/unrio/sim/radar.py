"""FMCW TDM-MIMO radar forward model: scene + trajectory → raw ADC frames (int16).

Beat-signal convention (common to every generator in unrio): a scatterer at range ``r`` (radar → scatterer
at the chirp's start time, evaluated per chirp loop ``l`` and TX slot ``m``), direction ``u`` (radar frame),
contributes to sample ``s`` of virtual element ``(a, e) = tx_pos + rx_pos``::

    A · exp(j [2π (f0 τ + S τ t_s) + π (a u_y − e u_z)]),   τ = 2r/c,  t_s = adc_start + s/fs,

chirp start ``t_frame + l·T_c + m·single_chirp_time``. Doppler and its aliasing therefore come from the
phase progression of the true ranges, not from a formula.

Vectorisation: ``exp(j2π f0 τ_{l,m,i}) · exp(jπ(a u_y − e u_z)_i)`` is a (chirp·tx·rx, N) matrix ``W`` and
``exp(j2π S τ̄_{b,i} t_s)`` a (N, samples) matrix ``F_b`` (two-level factorised exponentials), so one frame is
``X = W_b @ F_b`` per block ``b`` of chirp loops — a complex64 GEMM, O(N·chirps·tx·rx·samples) multiply-adds
but only O(N·(chirps·tx + samples)) transcendental calls. Range migration within the frame is kept at block
resolution (``τ̄_b`` is the block mean; blocks are chosen so a scatterer moves ≤ ¼ range bin within a block).

Amplitude (radar equation): ``A = K · √(σ · ρ(incidence)) · G(θ, φ) / r²`` with the one-way power pattern
``G = cos(θ)^{q_az} · cos(φ)^{q_el}`` (−3 dB at ±``az_half_power_deg`` / ±``el_half_power_deg``).
Also modelled: occlusion by ray casting, thermal noise, a static TX→RX coupling tone at near range plus ADC
DC offsets (constant over chirps — what DC removal removes), optional floor-bounce multipath ghosts, a fixed
small gain/phase imbalance per virtual channel (uncalibrated array), int16 quantisation with clipping.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from unrio.radar.config import C_MPS, RadarConfig
from unrio.radar.iq import encode_iiqq
from unrio.sim.trajectory import Trajectory
from unrio.sim.world import Scene, reflectivity


class RadarSimConfig(BaseModel):
    """Forward-model settings (ADC counts are int16 LSBs)."""

    model_config = ConfigDict(frozen=True)

    amplitude_scale: float = Field(4000.0, gt=0, description="counts for σ = 1 m² at 1 m on boresight")
    noise_std_counts: float = Field(3.0, ge=0, description="thermal noise, per I and per Q")
    max_scatterers: int = Field(1200, ge=1, description="strongest visible scatterers kept per frame")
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
    multipath_gain: float = Field(0.3, ge=0, description="amplitude factor of a floor-bounce ghost")
    n_ghosts: int = 60
    occlusion: bool = True
    channel_gain_error_db: float = Field(0.3, ge=0, description="1σ fixed per-(tx, rx) gain imbalance")
    channel_phase_error_deg: float = Field(3.0, ge=0, description="1σ fixed per-(tx, rx) phase imbalance")
    range_blocks: int | None = Field(None, description="chirp-loop blocks for range migration (None = auto)")


def antenna_gain(u: np.ndarray, sim: RadarSimConfig) -> np.ndarray:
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
    slot = np.empty(cfg.n_tx)
    for s, tx in enumerate(cfg.tx_order):
        slot[tx] = s
    loops = np.arange(cfg.chirp_loops)
    return t_frame_start + loops[:, None] * cfg.chirp_period_s + slot[None, :] * cfg.single_chirp_time_s


def _fast_time(cfg: RadarConfig, tau: np.ndarray) -> np.ndarray:
    """``(N, samples)`` = exp(j2π S τ (adc_start + s/fs)) via an outer product of two short exponentials."""
    n_s = cfg.samples_per_chirp
    q_n = 16 if n_s >= 16 else n_s
    p_n = -(-n_s // q_n)
    slope = cfg.frequency_slope_hz_per_s
    c0 = slope * tau * cfg.adc_start_time_s
    f = slope * tau / cfg.adc_sample_rate_hz
    e1 = _cis(c0[:, None] + f[:, None] * (q_n * np.arange(p_n))[None])
    e2 = _cis(f[:, None] * np.arange(q_n)[None])
    return (e1[:, :, None] * e2[:, None, :]).reshape(tau.size, p_n * q_n)[:, :n_s]


def auto_blocks(cfg: RadarConfig, ranges: np.ndarray, max_blocks: int = 8) -> int:
    """Number of chirp-loop blocks so a scatterer migrates ≤ ½ range bin within a block (≤ ¼ bin error)."""
    if ranges.size == 0:
        return 1
    mig = float(np.max(np.abs(ranges[-1, -1] - ranges[0, 0]))) / cfg.range_resolution_m
    need = max(1, int(np.ceil(mig / 0.5)))
    nb = 1
    while nb < need and nb < max_blocks and cfg.chirp_loops % (2 * nb) == 0:
        nb *= 2
    return nb


def beat_signal(cfg: RadarConfig, ranges_m: np.ndarray, dirs: np.ndarray, amps: np.ndarray,
                n_blocks: int | None = None, channel_gain: np.ndarray | None = None) -> np.ndarray:
    """Noise-free complex IQ ``(chirp, tx, rx, sample)`` (complex64) of N point scatterers.

    ``ranges_m (chirp_loops, n_tx, N)`` at each chirp's start (physical tx index), ``dirs (N, 3)`` unit
    directions in the radar frame, ``amps (N,)`` real or complex amplitudes (ADC counts);
    ``channel_gain (tx, rx)`` optional fixed complex gain per virtual channel (uncalibrated imbalance).
    """
    L, T, R, S = cfg.iq_shape
    N = dirs.shape[0]
    if N == 0:
        return np.zeros(cfg.iq_shape, np.complex64)
    tau = 2.0 * np.asarray(ranges_m, np.float64) / C_MPS
    vp = cfg.antenna.virtual_positions()  # (T, R, 2) (az, el) in λ/2 units
    ant = 0.5 * (vp[..., 0, None] * dirs[None, None, :, 1] - vp[..., 1, None] * dirs[None, None, :, 2])
    wa = _cis(ant) * np.asarray(amps).astype(np.complex64)[None, None, :]  # (T, R, N)
    if channel_gain is not None:
        wa *= np.asarray(channel_gain, np.complex64)[:, :, None]
    nb = n_blocks or auto_blocks(cfg, ranges_m)
    lb = L // nb
    # The exact phase is 2π(f0·τ_c + S·τ_c·t_s). Within a block the fast-time factor uses the block-mean
    # delay τ̄; the per-chirp remainder S·(τ_c − τ̄)·t_s is carried on the slow-time factor at the centre of
    # the ADC window, S·(τ_c − τ̄)·t_mid, so the chirp-to-chirp phase advances at the carrier of the window
    # centre (f0 + S·t_mid, as RadarConfig.wavelength_m assumes) with no jump between blocks. What is left,
    # S·(τ_c − τ̄)·(t_s − t_mid), is range migration within a block (≤ ¼ bin by auto_blocks).
    t_mid = cfg.adc_start_time_s + 0.5 * cfg.sampling_time_s
    out = np.empty((L, T, R, S), np.complex64)
    for b in range(nb):
        sl = slice(b * lb, (b + 1) * lb)
        tau_bar = tau[sl].mean(axis=(0, 1))  # (N,)
        ws = _cis(cfg.start_frequency_hz * tau[sl]
                  + cfg.frequency_slope_hz_per_s * (tau[sl] - tau_bar) * t_mid)  # (lb, T, N) slow time
        W = ws[:, :, None, :] * wa[None]  # (lb, T, R, N)
        F = _fast_time(cfg, tau_bar)
        out[sl] = (W.reshape(-1, N) @ F).reshape(lb, T, R, S)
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


class RadarSimulator:
    """Per-frame radar synthesis for one trace (owns the fixed coupling term; stateless otherwise)."""

    def __init__(self, cfg: RadarConfig, sim: RadarSimConfig, scene: Scene, traj: Trajectory,
                 T_body_radar: np.ndarray, seed: int):
        self.cfg, self.sim, self.scene, self.traj = cfg, sim, scene, traj
        self.T_body_radar = np.asarray(T_body_radar, float)
        self.seed = int(seed)
        crng = np.random.default_rng([self.seed & 0xFFFFFFFF, 77])
        self.coupling = coupling_signal(cfg, sim, crng)
        T, R = cfg.n_tx, cfg.n_rx
        self.channel_gain = (10 ** (crng.normal(0, sim.channel_gain_error_db, (T, R)) / 20)
                             * np.exp(1j * np.deg2rad(crng.normal(0, sim.channel_phase_error_deg, (T, R)))))
        # thermal-noise bank: 4 frames of complex Gaussian noise; each frame reads it at a random offset with
        # a random unit phase (cheap, and statistically fresh noise for any downstream use)
        n = int(np.prod(cfg.iq_shape))
        bank = np.random.default_rng([self.seed & 0xFFFFFFFF, 78]).standard_normal((4 * n, 2), dtype=np.float32)
        self._noise = np.concatenate([bank, bank[:n]]).view(np.complex64)[:, 0] * np.float32(sim.noise_std_counts)
        pl = [z for z, tag in zip(scene.prims.plane_z, scene.prims.plane_tag, strict=True)
              if tag in ("floor", "ground")]
        self.floor_z = float(min(pl)) if pl else None

    @property
    def active_time_s(self) -> float:
        return self.cfg.chirp_loops * self.cfg.chirp_period_s

    def frame_start(self, t_mid: float) -> float:
        return t_mid - 0.5 * self.active_time_s

    def select(self, t_mid: float) -> dict[str, np.ndarray]:
        """Visible scatterers at the frame centre: world positions over chirps, radar-frame directions,
        amplitudes and flags (``dynamic``, ``ghost``). The cull: range window, antenna lobe, facing surfaces,
        strongest ``preselect_factor × max_scatterers`` ray-cast for occlusion, strongest ``max_scatterers`` kept."""
        cfg, sim, scene = self.cfg, self.sim, self.scene
        tc = chirp_times(cfg, self.frame_start(t_mid))  # (L, T)
        p_c = radar_positions(self.traj, self.T_body_radar, tc.ravel())
        pose_m = radar_pose(self.traj, self.T_body_radar, np.array([t_mid]))
        p_m, R_m = pose_m.p[0], pose_m.R[0]
        r_max = sim.max_range_fraction * cfg.max_range_m

        sc = scene.scatterers
        dyn_pos_all, dyn_nrm, dyn_rcs, dyn_corner = scene.dynamic_scatterers(np.concatenate([[t_mid], tc.ravel()]))
        pos_mid = np.concatenate([sc.pos, dyn_pos_all[0]])
        nrm = np.concatenate([sc.normal, dyn_nrm])
        rcs = np.concatenate([sc.rcs_m2, dyn_rcs])
        corner = np.concatenate([sc.corner, dyn_corner])
        n_static = sc.n
        d = pos_mid - p_m
        r = np.linalg.norm(d, axis=1)
        keep = (r > sim.min_range_m) & (r < r_max)
        idx = np.nonzero(keep)[0]
        u_w = d[idx] / r[idx, None]
        u_r = u_w @ R_m
        g = antenna_gain(u_r, sim)
        n_i = nrm[idx]
        iso = ~np.any(n_i != 0, axis=1)
        cos_inc = -np.einsum("ij,ij->i", u_w, n_i)
        rho = np.where(iso, 1.0, reflectivity(cos_inc, corner[idx]))
        amp = sim.amplitude_scale * np.sqrt(rcs[idx] * rho) * g / r[idx] ** 2
        ok = (g > sim.min_gain) & (amp > 0)
        idx, u_w, u_r, amp = idx[ok], u_w[ok], u_r[ok], amp[ok]
        n_pre = int(sim.preselect_factor * sim.max_scatterers)
        if idx.size > n_pre:
            top = np.argpartition(-amp, n_pre)[:n_pre]
            idx, u_w, u_r, amp = idx[top], u_w[top], u_r[top], amp[top]
        is_dyn = idx >= n_static
        if sim.occlusion and idx.size:
            # static scatterers: anything nearer along the ray occludes (people in front of walls included);
            # dynamic ones sit inside their own body primitive, so only static geometry occludes them
            tol = np.where(corner[idx], 0.08, 0.03)
            prims, _, _ = scene.primitives_at(t_mid)
            vis = np.ones(idx.size, bool)
            st = ~is_dyn
            if st.any():
                t_hit, _ = prims.raycast(p_m, u_w[st], max_t=r_max)
                vis[st] = ~(t_hit < r[idx[st]] - tol[st])
            if is_dyn.any():
                t_hit, _ = scene.prims.raycast(p_m, u_w[is_dyn], max_t=r_max)
                vis[is_dyn] = ~(t_hit < r[idx[is_dyn]] - tol[is_dyn])
            idx, u_w, u_r, amp, is_dyn = idx[vis], u_w[vis], u_r[vis], amp[vis], is_dyn[vis]
        if idx.size > sim.max_scatterers:
            top = np.argpartition(-amp, sim.max_scatterers)[:sim.max_scatterers]
            idx, u_w, u_r, amp, is_dyn = idx[top], u_w[top], u_r[top], amp[top], is_dyn[top]
        # frame-centre positions; dynamic scatterers also get their positions at every chirp time
        L, T = tc.shape
        q_mid = pos_mid[idx]
        ghost = np.zeros(idx.size, bool)
        if sim.multipath and self.floor_z is not None and idx.size:
            # floor-bounce (double-reflection) ghost: the image of a static scatterer mirrored in the floor
            cand = np.nonzero(~is_dyn & (q_mid[:, 2] > self.floor_z + 0.1))[0]
            cand = cand[np.argsort(-amp[cand])][: sim.n_ghosts]
            if cand.size:
                gp = q_mid[cand].copy()
                gp[:, 2] = 2 * self.floor_z - gp[:, 2]
                dg = gp - p_m
                rg = np.linalg.norm(dg, axis=1)
                ug_r = (dg / rg[:, None]) @ R_m
                gg = antenna_gain(ug_r, sim)
                g0 = antenna_gain(u_r[cand], sim)
                r0 = np.linalg.norm(q_mid[cand] - p_m, axis=1)
                a_g = amp[cand] * sim.multipath_gain * gg / np.maximum(g0, 1e-9) * (r0 / rg) ** 2
                m = (rg < r_max) & (a_g > 0)
                ng = int(m.sum())
                q_mid = np.concatenate([q_mid, gp[m]])
                u_r = np.concatenate([u_r, ug_r[m]])
                amp = np.concatenate([amp, a_g[m]])
                is_dyn = np.concatenate([is_dyn, np.zeros(ng, bool)])
                ghost = np.concatenate([ghost, np.ones(ng, bool)])
                idx = np.concatenate([idx, idx[cand][m]])
        # |q − p(t)|² expanded around the frame-centre radar position: exact in float64 and, for static
        # scatterers, one small GEMM instead of a (chirps·tx, N, 3) norm
        pc = p_c - p_m  # (L·T, 3), centimetres
        q0 = q_mid - p_m
        r2 = (q0**2).sum(-1)[None] - 2 * pc @ q0.T + (pc**2).sum(-1)[:, None]
        if is_dyn.any():
            qd = dyn_pos_all[1:][:, idx[is_dyn] - n_static] - p_m  # (L·T, n_dyn, 3)
            r2[:, is_dyn] = ((qd - pc[:, None, :]) ** 2).sum(-1)
        ranges = np.sqrt(np.maximum(r2, 0.0)).reshape(L, T, -1)
        return {"ranges": ranges, "dirs": u_r, "amps": amp, "dynamic": is_dyn, "ghost": ghost, "index": idx,
                "pos": q_mid}

    def frame(self, t_mid: float, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
        """One frame centred at ``t_mid``: int16 IIQQ ``[chirp, tx, rx, 2·sample]`` and a small info dict."""
        sel = self.select(t_mid)
        x = beat_signal(self.cfg, sel["ranges"], sel["dirs"], sel["amps"], self.sim.range_blocks, self.channel_gain)
        x += self.coupling[None]
        if self.sim.noise_std_counts > 0:
            n = x.size
            off = int(rng.integers(0, 4 * n))
            rot = np.complex64(np.exp(1j * rng.uniform(0, 2 * np.pi)))
            x += (self._noise[off:off + n] * rot).reshape(x.shape)
        flat = x.view(np.float32)
        peak = float(max(flat.max(), -flat.min()))
        clipped = float(np.mean(np.abs(flat) > 32767)) if peak > 32767 else 0.0
        info = {"n_scatterers": int(sel["amps"].size), "n_dynamic": int(sel["dynamic"].sum()),
                "n_ghosts": int(sel["ghost"].sum()), "clipped_fraction": clipped, "peak_counts": peak}
        return encode_iiqq(x), info
