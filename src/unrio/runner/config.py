"""``RunConfig``: the one validated tree of everything a run depends on (front ends, back ends, runner).

Defaults live in code; YAML presets under ``configs/run/`` override parts of the tree
(:func:`load_run_config`). Every model forbids unknown keys and closed choices are literals, so a typo in a
preset fails with the path of the offending field. ``mode`` is set once at the top and copied into both back
ends' configs; setting a back end's own ``mode`` to something else is an error, not an override.
The resolved tree is written into every run directory (``config.json`` → ``run``) and printed by
``unrio config``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from unrio.errors import ConfigError
from unrio.files import read_yaml_mapping
from unrio.odometry.ekf_rio import EkfRioConfig
from unrio.odometry.smoother import PoseGraphConfig
from unrio.radar.cfar import CfarConfig
from unrio.resources import configs_dir
from unrio.runner.methods import METHODS, Method, Readout, method
from unrio.velocity.pointcloud import RansacConfig

Mode = Literal["2d", "3d"]
#: ``auto``: 3-D on a trace marked ``planar: false`` or whose IMU shows non-planar motion, else 2-D (per trace,
#: :func:`unrio.runner.loop.resolve_mode`)
RunMode = Literal["2d", "3d", "auto"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NetworkSettings(_Strict):
    """Learned front ends. ``weights``: None = the shipped checkpoint per branch; ``'random'`` = randomly
    initialised (model preset ``random_model``, seed ``random_seed``; plumbing checks); a path = one checkpoint
    for every network branch; ``{branch: path}`` per branch."""

    weights: str | dict[str, str] | None = None
    device: str = "cpu"
    dtype: Literal["fp32", "bf16"] = "fp32"
    num_threads: int | None = Field(1, ge=1, description="torch CPU threads for per-frame inference (1: one "
                                    "frame is too small to split, and a shared CPU makes more threads 25–30× "
                                    "slower; None: torch's default)")
    random_model: str = "tiny"
    random_seed: int = 0
    wls_ridge: float = Field(1e-6, ge=0, description="conditioning guard of the Doppler WLS")
    pitch_calib: bool | None = Field(None, description="refined read-outs: correct the answers by the per-trace "
                                     "pitch fitted against the IMU (unrio.velocity.pitch_calib); None: the default, "
                                     "unrio.velocity.network.pitch_calib_default (on for the IQ1M presets, off on "
                                     "ColoRadar)")


class GroundTruthSettings(_Strict):
    """The ``gt-velocity`` front end: ground truth + N(0, σ²I)."""

    sigma_mps: float = Field(0.05, gt=0)
    seed: int = 0


class CfarSettings(_Strict):
    """The classical front end: CFAR detection and RANSAC/LSQ velocity."""

    cfar: CfarConfig = CfarConfig()
    ransac: RansacConfig = RansacConfig()


class FrontEndsConfig(_Strict):
    network: NetworkSettings = NetworkSettings()
    gt: GroundTruthSettings = GroundTruthSettings()
    cfar: CfarSettings = CfarSettings()


class BackendsConfig(_Strict):
    """``imu_preset`` None = the trace's (simulator preset; ``gx5`` for ColoRadar, ``rio-handheld`` for ROS
    bags); the back-end configs' own ``imu_preset`` is filled from it per trace."""

    imu_preset: str | None = None
    pgo: PoseGraphConfig = PoseGraphConfig()
    ekf: EkfRioConfig = EkfRioConfig()


class RunnerSettings(_Strict):
    max_frames: int | None = Field(None, ge=1, description="stop after N frames per trace")
    skip_invalid: bool = Field(True, description="skip frames with dropped packets (counted)")
    divergence_m: float = Field(1e4, gt=0, description="|p| beyond which a method counts as diverged (m)")
    time_offset_s: float = Field(0.0, description="t_imu − t_radar added to the radar times before radar and IMU "
                                 "are matched (unrio calibrate); on top of an offset the reader took from --calib")
    input_gate: bool = Field(True, description="reject all-zero, saturated, clipped and structure-less radar "
                             "frames before the IQ front ends (unrio.velocity.sanity), counted")
    max_rejected_fraction: float = Field(0.5, ge=0, le=1, description="a method whose radar measurements are "
                                         "rejected on more than this share of frames is 'degraded'")
    max_speed_mps: float = Field(40.0, gt=0, description="estimated speed beyond which a method has diverged "
                                 "(m/s; no platform unrio targets moves faster)")
    max_accel_mps2: float = Field(100.0, gt=0, description="estimated acceleration (state to state) beyond which "
                                  "a method has diverged (m/s², ~10 g)")
    max_recoveries_per_min: float = Field(6.0, ge=0, description="back-end recoveries per minute beyond which a "
                                          "method is 'degraded'")
    max_gated_fraction: float = Field(0.5, ge=0, le=1, description="share of measurements the back end refused "
                                      "(innovation gate / guards) beyond which a method is 'degraded'")
    max_nis_mean: float | None = Field(None, gt=0, description="mean NIS (3 dof; consistent: 3) of the accepted "
                                       "velocity updates beyond which a method is 'degraded'; None (default): "
                                       "not used — the mean is set by single outliers (held-out runs of the refined "
                                       "unrio-velocity read-out reach 1e4–1e5 from one update of NIS ~1e6 while "
                                       "74 % or less of their updates are above the bound; RESULTS_reliability.md)")
    max_nis_share_above: float = Field(0.95, ge=0, le=1, description="share of accepted updates whose NIS exceeds "
                                       "the χ²₃ 99 % bound 11.34 (consistent: 0.01) beyond which a method is "
                                       "'degraded' (0.95: Σ about 5× too small; held-out pc and unrio-velocity "
                                       "runs measured ≤ 0.81, network read-outs on the 4-s test trace ≤ 0.87)")
    min_nis_updates: int = Field(20, ge=1, description="accepted updates needed before the NIS criteria apply")
    trim_heap_every: int | None = Field(100, ge=1, description="return the C heap's free pages to the OS "
                                        "(glibc malloc_trim) every N frames: keeps the resident memory of a long "
                                        "network pass flat (~2 ms a call); None: never")


class MethodOverride(_Strict):
    """A method derived from a table entry ``base``: another read-out and/or a constant covariance."""

    name: str
    base: str
    readout: Readout | None = None
    cov_override: list[list[float]] | None = None
    description: str = ""

    def resolve(self) -> Method:
        m = method(self.base)
        m = m.with_readout(self.name, self.readout or m.readout, self.description)
        return m if self.cov_override is None else m.with_cov(self.name, self.cov_override, self.description)

    @classmethod
    def of(cls, m: Method) -> MethodOverride:
        """The override that reproduces ``m`` (a table entry with another name, read-out or covariance)."""
        base = m.name.partition("@")[0]
        return cls(name=m.name, base=base, readout=m.readout, description=m.description,
                   cov_override=None if m.cov_override is None else [list(r) for r in m.cov_override])


class RunConfig(_Strict):
    """Everything a run depends on. ``methods``: table names, ``'all'`` or derived methods."""

    methods: list[str | MethodOverride] = Field(default_factory=lambda: ["all"])
    mode: RunMode = "auto"
    frontends: FrontEndsConfig = FrontEndsConfig()
    backends: BackendsConfig = BackendsConfig()
    runner: RunnerSettings = RunnerSettings()

    @model_validator(mode="after")
    def _one_mode(self) -> RunConfig:
        for key, cfg in (("pgo", self.backends.pgo), ("ekf", self.backends.ekf)):
            if self.mode != "auto" and "mode" in cfg.model_fields_set and cfg.mode != self.mode:
                raise ValueError(f"backends.{key}.mode = {cfg.mode!r} contradicts mode = {self.mode!r} "
                                 f"(set mode once, at the top)")
        if self.mode == "auto":  # resolved per trace (with_mode); the back ends' own mode is not used before
            self.resolved_methods()
            return self
        self.backends = self.backends.model_copy(update={
            "pgo": self.backends.pgo.model_copy(update={"mode": self.mode}),
            "ekf": self.backends.ekf.model_copy(update={"mode": self.mode})})
        self.resolved_methods()  # unknown names fail here, not mid-run
        return self

    def with_mode(self, mode: Mode) -> RunConfig:
        """This config with ``mode`` set (and copied into both back ends)."""
        data = self.model_dump(mode="json")
        data["mode"] = mode
        for key in ("pgo", "ekf"):
            data["backends"][key].pop("mode", None)
        return RunConfig.model_validate(data)

    def resolved_methods(self) -> list[Method]:
        """The methods to run, in the order given (``'all'`` = the table), without duplicates."""
        out: list[Method] = []
        for m in self.methods:
            if isinstance(m, MethodOverride):
                out.append(m.resolve())
            elif m == "all":
                out += list(METHODS.values())
            else:
                out.append(method(m))
        seen: set[str] = set()
        return [m for m in out if not (m.name in seen or seen.add(m.name))]


def run_config_presets() -> list[str]:
    """Names of the shipped presets (``configs/run/*.yaml``)."""
    return sorted(p.stem for p in (configs_dir() / "run").glob("*.yaml"))


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_run_config(source: str | Path | None = None, overrides: dict | None = None) -> RunConfig:
    """A :class:`RunConfig` from a preset name (``configs/run/<name>.yaml``) or a YAML path (None: the
    defaults), with ``overrides`` (a nested dict, e.g. from CLI options) merged on top.

    Raises :class:`ConfigError` naming the file and the offending field.
    """
    data: dict = {}
    where = "defaults"
    if source is not None:
        path = Path(source)
        if not path.is_file():
            path = configs_dir() / "run" / f"{source}.yaml"
        if not path.is_file():
            raise ConfigError(f"{source}: field 'config': expected a YAML file or one of the presets "
                              f"{run_config_presets()}, found neither")
        where = str(path)
        data = read_yaml_mapping(path, error=ConfigError, what="run config")
    data = _merge(data, overrides or {})
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        errs = "; ".join(f"field '{'.'.join(map(str, e['loc']))}': {e['msg']}" for e in exc.errors())
        raise ConfigError(f"{where}: {errs}") from None
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
