"""``unrio spectrum``: draw the range–Doppler and range–azimuth images of one raw radar frame.

FRAME is a ``.npy`` raw frame (complex ``(chirp, tx, rx, sample)``, or int16 IIQQ ``[chirp, tx, rx,
2·sample]`` / ColoRadar ``(tx, rx, chirp, sample, 2)``), a ``.bin`` frame (IIQQ or ColoRadar bytes), or a
trace folder (read through ``unrio.datasets.registry.open_trace``) with ``--frame N``. ``--example``
synthesises a frame of point targets instead (``unrio.radar.synth``). The helpers :func:`load_frame` and
:func:`render_spectrum` are the library API the command uses.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from unrio.radar.config import RadarConfig

LAYOUTS = ("iiqq", "coloradar", "npy")


def load_frame(path: str | Path, preset_name: str | None = "iq1m-indoor", frame: int = 0,
               layout: str | None = None) -> tuple[np.ndarray, RadarConfig, str]:
    """Read one raw frame → ``(complex64 IQ (chirp, tx, rx, sample), radar config, description)``.

    ``layout`` (``iiqq``, ``coloradar``, ``npy``) overrides the guess from the suffix and dtype; a trace
    folder brings its own radar config (``preset_name`` is then ignored unless the trace has none).
    """
    import numpy as np

    from unrio.errors import ConfigError, DatasetError, FormatError
    from unrio.radar.config import preset
    from unrio.radar.iq import decode_coloradar, decode_iiqq
    from unrio.radar.spectrum import check_iq

    path = Path(path)
    if layout is not None and layout not in LAYOUTS:
        raise ConfigError(f"--layout: expected one of {list(LAYOUTS)}, found {layout!r}")
    if not path.exists():
        raise DatasetError(f"{path}: not found (expected a .npy or .bin raw radar frame, or a trace folder)")
    if path.is_dir():
        try:
            from unrio.datasets.registry import open_trace
        except ImportError as exc:
            raise DatasetError(f"{path}: reading trace folders needs unrio.datasets.registry, which is not "
                               f"available in this install ({exc})") from None
        trace = open_trace(path)
        cfg = trace.radar or (preset(preset_name) if preset_name else None)
        if cfg is None:
            raise DatasetError(f"{path}: trace has no radar config and no --preset was given")
        if not 0 <= frame < trace.n_frames:
            raise DatasetError(f"{path}: field '--frame': expected 0 ≤ N < {trace.n_frames}, found {frame}")
        return check_iq(trace.iq(frame), cfg, f"{path}[{frame}]"), cfg, f"{path.name} frame {frame}"
    cfg = preset(preset_name or "iq1m-indoor")
    if path.suffix == ".npy":
        arr = np.load(path, allow_pickle=False)
        if np.iscomplexobj(arr) or layout == "npy":
            return check_iq(arr, cfg, str(path)), cfg, path.name
        if arr.dtype != np.int16:
            raise FormatError(f"{path}: expected complex (chirp, tx, rx, sample) or int16 raw ADC, found "
                              f"{arr.dtype} {list(arr.shape)}")
        raw: np.ndarray | bytes = arr
    elif path.suffix == ".bin":
        if layout == "npy":
            raise ConfigError(f"{path}: --layout npy needs a .npy file")
        raw = path.read_bytes()
    else:
        raise FormatError(f"{path}: expected a .npy or .bin frame or a trace folder, found suffix "
                          f"{path.suffix!r}")
    lay = layout or ("coloradar" if cfg.name == "coloradar" else "iiqq")
    decode = decode_coloradar if lay == "coloradar" else decode_iiqq
    return decode(raw, cfg.iq_shape, what=str(path)), cfg, path.name


def render_spectrum(iq: np.ndarray, cfg: RadarConfig, out: str | Path, title: str = "") -> dict[str, float]:
    """Save range–Doppler (dB over velocity m/s × range m) and range–azimuth (dB on a top-down x/y map in m)
    images of one frame as a PNG. Returns the strongest range–Doppler cell ``{range_m, velocity_mps}``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from unrio.radar import spectrum as sp

    rd = sp.range_doppler_power(iq, cfg)                                     # (D, R)
    n_a = 64
    _, _, n_rows, _ = cfg.antenna.grid_indices
    cube = sp.spectrum_cube(iq, cfg, sp.SpectrumConfig(elevation_size=n_rows, azimuth_size=n_a))
    ra = (np.abs(cube) ** 2).sum(axis=(0, 1))                                # (A, R)
    r_m = sp.range_bins_m(cfg)
    v_mps = sp.doppler_bins_mps(cfg)
    dr, dv = cfg.range_resolution_m, cfg.velocity_resolution_mps

    def db(p):
        p = 10 * np.log10(p + 1e-12 * p.max() + 1e-30)
        return p - p.max()

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 5.2), constrained_layout=True)
    im0 = ax0.imshow(db(rd).T, origin="lower", aspect="auto", cmap="viridis", vmin=-60, vmax=0,
                     extent=(v_mps[0] - dv / 2, v_mps[-1] + dv / 2, r_m[0] - dr / 2, r_m[-1] + dr / 2))
    ax0.set_xlabel("radial velocity (m/s, + = receding)")
    ax0.set_ylabel("range (m)")
    ax0.set_title("range–Doppler (Σ over virtual channels)")
    fig.colorbar(im0, ax=ax0, label="power (dB, rel. max)")

    s_edges = np.clip(2.0 * (np.arange(n_a + 1) - n_a // 2 - 0.5) / n_a, -1.0, 1.0)  # sine of az bin edges
    th = np.arcsin(s_edges)
    r_edges = np.r_[r_m - dr / 2, r_m[-1] + dr / 2].clip(0.0)
    th_g, r_g = np.meshgrid(th, r_edges, indexing="ij")
    im1 = ax1.pcolormesh(r_g * np.sin(th_g), r_g * np.cos(th_g), db(ra), cmap="viridis", vmin=-35, vmax=0,
                         shading="flat")
    ax1.set_xlim(r_m[-1], -r_m[-1])                                          # left (+y) drawn on the left
    ax1.set_ylim(0, r_m[-1])
    ax1.set_aspect("equal")
    ax1.set_xlabel("y (m, + = left)")
    ax1.set_ylabel("x (m, forward)")
    ax1.set_title("range–azimuth (Σ over Doppler, elevation)")
    fig.colorbar(im1, ax=ax1, label="power (dB, rel. max)")
    fig.suptitle(title or f"radar '{cfg.name}'")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    d, r = np.unravel_index(np.argmax(rd), rd.shape)
    return {"range_m": float(r_m[r]), "velocity_mps": float(v_mps[d])}


def register(app: typer.Typer) -> None:
    @app.command("spectrum")
    def spectrum(
        frame_path: Path | None = typer.Argument(None, metavar="FRAME",
                                                 help=".npy / .bin raw frame, or a trace folder."),
        out: Path = typer.Option(Path("spectrum.png"), "--out", "-o", help="PNG to write."),
        preset_name: str = typer.Option("iq1m-indoor", "--preset",
                                        help="Radar preset for raw files: iq1m-indoor, iq1m-outdoor, "
                                             "iq1m-bike, coloradar."),
        frame: int = typer.Option(0, "--frame", help="Frame index inside a trace folder."),
        layout: str | None = typer.Option(None, "--layout", help="Raw layout: iiqq, coloradar or npy "
                                                                 "(default: from suffix/dtype/preset)."),
        example: bool = typer.Option(False, "--example", help="Synthesise a frame of point targets."),
    ) -> None:
        """Draw range–Doppler and range–azimuth images of one raw radar frame."""
        from unrio.errors import UnrioError
        from unrio.runner.rundir import ensure_writable

        try:
            ensure_writable(out.parent if str(out.parent) else Path("."), "--out")
            if example:
                from unrio.radar.config import preset
                from unrio.radar.synth import example_targets, point_targets_iq

                cfg = preset(preset_name)
                iq = point_targets_iq(cfg, example_targets(cfg), noise_std=1.0, seed=0)
                what = f"synthetic point targets ({cfg.name})"
            elif frame_path is None:
                typer.secho("error: give a FRAME (.npy/.bin file or trace folder) or --example", err=True,
                            fg=typer.colors.RED)
                raise typer.Exit(2)
            else:
                iq, cfg, what = load_frame(frame_path, preset_name, frame, layout)
            top = render_spectrum(iq, cfg, out, title=f"{what} — radar '{cfg.name}'")
        except UnrioError as exc:
            typer.secho(f"error: {exc}", err=True, fg=typer.colors.RED)
            raise typer.Exit(2) from None
        typer.echo(f"wrote {out} ({what}; strongest cell {top['range_m']:.2f} m, "
                   f"{top['velocity_mps']:+.2f} m/s)")
