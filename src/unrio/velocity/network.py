"""Learned ego-velocity front ends: UNRIO velocity / Doppler (+ dedicated Doppler uncertainty) and GRT.

``NetworkVelocityEstimator(branch, weights, radar_cfg)`` turns one complex IQ frame into a
:class:`~unrio.velocity.measurement.VelocityMeasurement`:

=============== ================== =================================================================
branch          ``name``           velocity and covariance
=============== ================== =================================================================
``velocity``    ``unrio-velocity`` velocity head; ``cov = diag(exp(ℓ_v))`` (per-axis log-variance head)
``doppler``     ``unrio-doppler``  WLS over the Doppler image, weights ``exp(−ℓ_r)`` (depth log-variance,
                                   paper §III-D); ``cov = s·(DᵀWD)⁻¹``
``doppler-unc`` ``unrio-doppler-   same WLS with weights ``exp(−ℓ_d)`` from the dedicated Doppler
                unc``              log-variance output
``grt``         ``grt``            velocity head of the GRT baseline; fixed ``cov = 0.01·I`` (m²/s²)
=============== ================== =================================================================

``s`` is the global covariance scale fitted on training data after stage 3 (stored in the checkpoint;
1 if absent). Front end: :class:`unrio.radar.spectrum.TorchSpectrum` with the model preset's angle padding
and range crop. Default weights: the shipped file for the radar preset in :func:`unrio.resources.weights_dir`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from unrio.errors import ConfigError, EstimationError, ModelError
from unrio.geometry import wls_velocity
from unrio.radar.config import RadarConfig
from unrio.velocity.measurement import Rejection, VelocityEstimator, VelocityMeasurement

BRANCHES = ("velocity", "doppler", "doppler-unc", "grt")
NAMES = {"velocity": "unrio-velocity", "doppler": "unrio-doppler", "doppler-unc": "unrio-doppler-unc",
         "grt": "grt"}
#: checkpoint file stem per branch (doppler-unc shares the Doppler-branch model)
_WEIGHT_STEM = {"velocity": "unrio-velocity", "doppler": "unrio-doppler", "doppler-unc": "unrio-doppler",
                "grt": "grt"}
#: radar preset → shipped weight family
_FAMILY = {"iq1m-indoor": "iq1m", "iq1m-outdoor": "iq1m", "coloradar": "coloradar"}
GRT_COV_MPS2 = 0.01


def weight_file_name(branch: str, radar_name: str) -> str | None:
    """File name of the shipped checkpoint for ``branch`` on ``radar_name`` (None: no family for that radar)."""
    fam = _FAMILY.get(radar_name)
    return f"{_WEIGHT_STEM[branch]}-{fam}.safetensors" if fam else None


def default_weights(branch: str, radar_name: str) -> Path:
    """The shipped checkpoint for ``branch`` on radar preset ``radar_name``; :class:`ModelError` if none."""
    from unrio.resources import weights_dir

    name = weight_file_name(branch, radar_name)
    path = weights_dir() / name if name else None
    if path is None or not path.is_file():
        shipped = sorted(p.name for p in weights_dir().glob("*.safetensors"))
        raise ModelError(f"{weights_dir()}: no shipped weights for branch '{branch}' on radar '{radar_name}' "
                         f"(shipped: {shipped}); train one (unrio train) and pass --weights")
    return path


class NetworkVelocityEstimator(VelocityEstimator):
    """Per-frame learned ego-velocity (radar frame, m/s) with covariance. Stateless across frames."""

    def __init__(self, branch: str = "velocity", weights: str | Path | None = None,
                 radar_cfg: RadarConfig | None = None, device: str = "cpu", dtype: str = "fp32",
                 wls_ridge: float = 1e-6):
        from unrio.model.checkpoint import load_checkpoint, read_metadata
        from unrio.radar.config import preset

        if branch not in BRANCHES:
            raise ConfigError(f"NetworkVelocityEstimator: field 'branch': expected one of {BRANCHES}, found "
                              f"{branch!r}")
        if dtype not in ("fp32", "bf16"):
            raise ConfigError(f"NetworkVelocityEstimator: field 'dtype': expected 'fp32' or 'bf16', found {dtype!r}")
        self.branch, self.name, self.dtype, self.wls_ridge = branch, NAMES[branch], dtype, wls_ridge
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
        from unrio.radar.spectrum import TorchSpectrum

        self.frontend = TorchSpectrum(radar_cfg, self.model.cfg.spectrum_config(radar_cfg)).to(self.device)
        from unrio.model.losses import directions

        self.dirs, self.visible = directions(self.model.cfg.output_grid)
        cal = self.meta.get("calibration") or {}
        key = "doppler" if branch == "doppler-unc" else "depth"
        self.cov_scale = float((cal.get("wls_scale") or {}).get(key, 1.0))

    def _check(self, meta: dict, presets: dict) -> None:
        cfg = self.model.cfg
        is_grt = cfg.encoding == "grt" and not cfg.uncertainty
        if (self.branch == "grt") != is_grt:
            raise ModelError(f"{self.weights}: field 'branch': expected a {'GRT' if self.branch == 'grt' else 'UNRIO'} "
                             f"checkpoint for branch '{self.branch}', found encoding={cfg.encoding}, "
                             f"uncertainty={cfg.uncertainty}")
        trained = meta.get("branch")
        need = {"velocity": "velocity", "grt": "grt", "doppler": "doppler", "doppler-unc": "doppler"}[self.branch]
        if trained is not None and trained != need:
            raise ModelError(f"{self.weights}: field 'branch': expected a checkpoint trained for '{need}', found "
                             f"'{trained}'")
        if self.branch == "doppler-unc" and not cfg.doppler_uncertainty:
            raise ModelError(f"{self.weights}: field 'model.doppler_uncertainty': expected True for branch "
                             f"'doppler-unc', found False")
        if self.branch != "grt" and meta.get("stage", 3) < 3:
            import logging

            logging.getLogger("unrio.velocity").warning("%s: stage-%s checkpoint: its uncertainty is untrained",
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

    def predict(self, iq_batch) -> dict[str, np.ndarray]:
        """Batched inference. Returns numpy arrays: ``v_radar (B, 3)`` m/s, ``cov (B, 3, 3)`` m²/s², and in SI
        units what the branch uses: ``depth_m``, ``doppler_mps``, ``depth_logvar``/``doppler_logvar`` (ln SI²)
        ``(B, O_E, O_A)``, ``velocity_logvar (B, 3)``."""
        g = self.geometry
        x = self.spectrum(iq_batch)
        heads = {"velocity": ("velocity", "velocity_unc"), "grt": ("velocity",),
                 "doppler": ("dense", "dense_unc"), "doppler-unc": ("dense", "dense_unc")}[self.branch]
        with torch.no_grad(), torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.dtype == "bf16"):
            o = self.model({"spectrum": x}, heads=heads)
        o = {k: v.float().cpu() for k, v in o.items()}
        res: dict[str, np.ndarray] = {}
        if self.branch in ("velocity", "grt"):
            v = (o["velocity"] * g.v_max_mps).double()
            res["v_radar"] = v.numpy()
            if self.branch == "grt":
                cov = torch.eye(3, dtype=torch.float64).expand(v.shape[0], 3, 3) * GRT_COV_MPS2
            else:
                lv = (o["velocity_logvar"] + g.log_velocity_scale).double()
                res["velocity_logvar"] = lv.numpy()
                cov = torch.diag_embed(torch.exp(lv))
            res["cov"] = cov.numpy().copy()
            return res
        dop = (o["doppler"] * g.v_max_mps).double()
        lv_r = (o["depth_logvar"] + g.log_depth_scale).double()
        res.update(depth_m=(o["depth"] * g.depth_max_m).numpy(), doppler_mps=dop.numpy(), depth_logvar=lv_r.numpy())
        if "doppler_logvar" in o:
            res["doppler_logvar"] = (o["doppler_logvar"] + g.log_velocity_scale).double().numpy()
        lv = res["doppler_logvar"] if self.branch == "doppler-unc" else res["depth_logvar"]
        v, cov = wls_velocity(dop.numpy(), lv, self.dirs.double().numpy(), self.visible.numpy(),
                              scale=self.cov_scale, ridge=self.wls_ridge)
        res["v_radar"], res["cov"] = v, 0.5 * (cov + np.swapaxes(cov, -1, -2))
        return res

    def __call__(self, t_s: float, iq: np.ndarray) -> VelocityMeasurement | Rejection:
        try:
            r = self.predict(np.asarray(iq)[None])
        except EstimationError as exc:
            return Rejection(float(t_s), f"wls: {exc}", self.name)
        m = VelocityMeasurement(float(t_s), r["v_radar"][0], r["cov"][0], self.name,
                                {"weights": str(self.weights)})
        if not m.is_valid():
            return Rejection(float(t_s), "non-finite or non-PD network output", self.name)
        return m
