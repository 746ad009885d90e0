"""TI evaluation-board antenna layouts → :class:`~unrio.radar.config.AntennaArray`.

Each :class:`Board` lists the physical TX and RX positions in half-wavelength units with unrio's
convention (``az`` grows toward the radar's *right*, ``el`` upward; see :class:`AntennaArray`), the TX
order in which the device numbers them (TX1 = index 0), the per-(tx, rx) phase flip some boards need
(patch antennas fed from the opposite side), and the DCA1000 raw-data family of the chip
(:mod:`unrio.datasets.dca1000`). The spectrum front end and the angle-bin directions use the resulting
``AntennaArray`` unchanged; phase flips are applied to the IQ when a capture is decoded
(:func:`apply_phase_flips`), so they never reach the FFT code.

Sources (descriptions, no code): TI's people-tracking configurations (``antGeometry0/1``, ``antPhaseRot``
for IWR6843AOP and IWR6843ISK-ODS: virtual azimuth / elevation offsets in λ/2 with TI's signs, which are
the negatives of ours — TI's IWR6843ISK geometry ``0 -1 -2 -3 -2 -3 -4 -5 -4 -5 -6 -7`` /
``0 0 0 0 -1 -1 -1 -1 0 0 0 0`` maps onto the AWR1843BOOST layout of DESIGN.md), the xwr package's
virtual-array drawings (AWR1642BOOST 1 × 8; AWR1843AOP 4 × 3; AWR2944EVM 2 × 12 with the elevated row
0.8 λ up), and the BOOST user guides (AWR1443/AWR1243/AWR1843/IWR6843ISK share one 3-TX layout: TX1 and
TX3 2 λ apart, TX2 between them and λ/2 up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from unrio.errors import ConfigError
from unrio.radar.config import AntennaArray

_RX4 = ((0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0))
_TX3_BOOST = ((0.0, 0.0), (2.0, 1.0), (4.0, 0.0))  # TX1, TX2 (λ/2 up), TX3


@dataclass(frozen=True)
class Board:
    """One board's antennas. ``tx``/``rx``: ``(az, el)`` in λ/2 (az to the right, el up), in device order
    (TX1/RX1 first). ``phase``: ``(n_tx, n_rx)`` ±1 multiplying the decoded IQ of each channel.
    ``family``: DCA1000 raw layout (``xwr14`` = xWR12xx/14xx, ``xwr16`` = xWR16xx/18xx/68xx/29xx).
    ``el_spacing_half_wavelengths``: true spacing of one elevation grid row (1.0 = λ/2); where it differs
    the elevation angle of an FFT bin is ``asin(u_z_grid / spacing)``, azimuth is exact."""

    name: str
    chip: str
    family: str
    tx: tuple[tuple[float, float], ...]
    rx: tuple[tuple[float, float], ...]
    phase: tuple[tuple[float, ...], ...] | None = None
    el_spacing_half_wavelengths: float = 1.0
    description: str = ""

    @property
    def n_tx(self) -> int:
        return len(self.tx)

    @property
    def n_rx(self) -> int:
        return len(self.rx)

    def _check_subset(self, idx: tuple[int, ...] | None, n: int, what: str) -> tuple[int, ...]:
        if idx is None:
            return tuple(range(n))
        idx = tuple(int(i) for i in idx)
        if not idx or len(set(idx)) != len(idx) or min(idx) < 0 or max(idx) >= n:
            raise ConfigError(f"board '{self.name}': field '{what}': expected distinct indices in 0..{n - 1} "
                              f"(0 = {what[:2].upper()}1), found {list(idx)}")
        return tuple(sorted(idx))

    def array(self, tx_enabled: tuple[int, ...] | None = None,
              rx_enabled: tuple[int, ...] | None = None) -> AntennaArray:
        """The :class:`AntennaArray` of the enabled channels (0-based device indices, default all)."""
        t = self._check_subset(tx_enabled, self.n_tx, "tx_enabled")
        r = self._check_subset(rx_enabled, self.n_rx, "rx_enabled")
        return AntennaArray(tx=tuple(self.tx[i] for i in t), rx=tuple(self.rx[i] for i in r), name=self.name)

    def phase_flips(self, tx_enabled: tuple[int, ...] | None = None,
                    rx_enabled: tuple[int, ...] | None = None) -> np.ndarray | None:
        """``(n_tx_enabled, n_rx_enabled)`` ±1 factors, or None when the board has no flips."""
        if self.phase is None:
            return None
        t = self._check_subset(tx_enabled, self.n_tx, "tx_enabled")
        r = self._check_subset(rx_enabled, self.n_rx, "rx_enabled")
        p = np.asarray(self.phase, dtype=np.float32)
        return p[np.ix_(t, r)]


def _rot_phase(rx_signs: tuple[float, ...], n_tx: int) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(rx_signs) for _ in range(n_tx))


def _from_ti_geometry(g_az: list[int], g_el: list[int], n_tx: int, n_rx: int
                      ) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
    """TI ``antGeometry0/1`` (virtual offsets, TX-major, TI signs) → our (tx, rx) positions.

    Ours are the negated TI offsets; the RX positions are TX1's row of the virtual array, each TX the
    offset of its row from TX1's. Raises if the virtual array is not a sum of TX and RX positions.
    """
    v = -np.asarray([g_az, g_el], dtype=float).T.reshape(n_tx, n_rx, 2)
    rx = v[0]
    tx = v[:, 0] - rx[0]
    if not np.allclose(tx[:, None, :] + rx[None, :, :], v):
        raise ConfigError("antGeometry: virtual positions are not tx + rx sums (not a MIMO product array)")
    return tuple(map(tuple, tx.tolist())), tuple(map(tuple, rx.tolist()))


def array_from_ti_geometry(g_az: list[int], g_el: list[int], n_tx: int, n_rx: int,
                           name: str = "antGeometry") -> AntennaArray:
    """An :class:`AntennaArray` from a TI ``.cfg``'s ``antGeometry0`` (azimuth) / ``antGeometry1``
    (elevation) lines: ``n_tx·n_rx`` virtual offsets in λ/2, TX-major, in TI's signs."""
    if len(g_az) != n_tx * n_rx or len(g_el) != n_tx * n_rx:
        raise ConfigError(f"{name}: expected {n_tx * n_rx} virtual offsets per line ({n_tx} TX × {n_rx} RX), "
                          f"found {len(g_az)} / {len(g_el)}")
    tx, rx = _from_ti_geometry(g_az, g_el, n_tx, n_rx)
    return AntennaArray(tx=tx, rx=rx, name=name)


_AOP_TX, _AOP_RX = _from_ti_geometry([-1, -1, 0, 0, -3, -3, -2, -2, -1, -1, 0, 0],
                                     [-1, 0, -1, 0, -3, -2, -3, -2, -3, -2, -3, -2], 3, 4)
_ODS_TX, _ODS_RX = _from_ti_geometry([0, 0, -1, -1, -2, -2, -3, -3, -2, -2, -3, -3],
                                     [0, -1, -1, 0, 0, -1, -1, 0, -2, -3, -3, -2], 3, 4)

BOARDS: dict[str, Board] = {b.name: b for b in (
    Board("awr1843boost", "AWR1843", "xwr16", _TX3_BOOST, _RX4,
          description="3 TX × 4 RX → 2 × 8 virtual (TX2 row λ/2 up at columns 2..5); the IQ1M radar"),
    Board("iwr1843boost", "IWR1843", "xwr16", _TX3_BOOST, _RX4, description="as AWR1843BOOST"),
    Board("awr1443boost", "AWR1443", "xwr14", _TX3_BOOST, _RX4, description="as AWR1843BOOST (3 TX × 4 RX)"),
    Board("iwr1443boost", "IWR1443", "xwr14", _TX3_BOOST, _RX4, description="as AWR1843BOOST (3 TX × 4 RX)"),
    Board("awr1243boost", "AWR1243", "xwr14", _TX3_BOOST, _RX4,
          description="as AWR1843BOOST; front-end only chip (raw ADC via LVDS + DCA1000)"),
    Board("iwr1642boost", "IWR1642", "xwr16", ((0.0, 0.0), (4.0, 0.0)), _RX4,
          description="2 TX × 4 RX → 1 × 8 linear virtual array, no elevation"),
    Board("awr1642boost", "AWR1642", "xwr16", ((0.0, 0.0), (4.0, 0.0)), _RX4, description="as IWR1642BOOST"),
    Board("iwr6843isk", "IWR6843", "xwr16", _TX3_BOOST, _RX4,
          description="as AWR1843BOOST (TI geometry 0 -1 -2 -3 -2 … / 0 0 0 0 -1 …), 60 GHz"),
    Board("iwr6843isk-ods", "IWR6843", "xwr16", _ODS_TX, _ODS_RX, _rot_phase((1, -1, -1, 1), 3),
          description="4 × 4 virtual grid (ODS antennas); RX2/RX3 180° flipped (antPhaseRot 1 -1 -1 1 …)"),
    Board("iwr6843aop", "IWR6843AOP", "xwr16", _AOP_TX, _AOP_RX, _rot_phase((1, -1, 1, -1), 3),
          description="antenna-on-package, 4 × 4 virtual grid with 12 elements; RX2/RX4 180° flipped "
                      "(antPhaseRot 1 -1 1 -1 …); the RIO demo bag's radar"),
    Board("awr1843aop", "AWR1843AOP", "xwr16", ((0.0, 0.0), (1.0, 0.0), (2.0, 0.0)),
          ((0.0, 0.0), (0.0, -1.0), (0.0, -2.0), (0.0, -3.0)),
          description="antenna-on-package, 4 (el) × 3 (az) virtual grid: TX along azimuth, RX1 on top"),
    Board("awr2944evm", "AWR2944", "xwr16", ((0.0, 0.0), (2.0, 1.0), (4.0, 0.0), (8.0, 0.0)), _RX4,
          el_spacing_half_wavelengths=1.6,
          description="4 TX × 4 RX → 2 × 12 virtual; TX2's row is 0.8 λ up (1.6 grid units: elevation bins "
                      "are scaled, azimuth exact)"),
)}

#: chip name as mmWave Studio logs it (``select_chip_version,AR1243``) → default board
CHIP_DEFAULT_BOARD = {"AR1243": "awr1243boost", "AR1443": "awr1443boost", "AR1642": "iwr1642boost",
                      "AR1843": "awr1843boost", "AR6843": "iwr6843isk", "AR6843AOP": "iwr6843aop",
                      "AR2944": "awr2944evm", "XWR1243": "awr1243boost", "XWR1443": "awr1443boost",
                      "XWR1642": "iwr1642boost", "XWR1843": "awr1843boost", "XWR6843": "iwr6843isk",
                      "XWR2944": "awr2944evm"}


def board(name: str) -> Board:
    """Look a board up by name (case-insensitive; ``-``/``_`` ignored)."""
    key = name.strip().lower().replace("_", "-")
    if key in BOARDS:
        return BOARDS[key]
    alt = {k.replace("-", ""): b for k, b in BOARDS.items()}
    if key.replace("-", "") in alt:
        return alt[key.replace("-", "")]
    raise ConfigError(f"board: expected one of {sorted(BOARDS)}, found {name!r}")


def board_for_chip(chip: str | None) -> Board | None:
    """The default board of a chip name (``AR1243``, ``xWR1843``, ``IWR6843`` …), or None if unknown."""
    if not chip:
        return None
    c = chip.strip().upper().replace("IWR", "AR").replace("AWR", "AR")
    return BOARDS[CHIP_DEFAULT_BOARD[c]] if c in CHIP_DEFAULT_BOARD else None


def apply_phase_flips(iq: np.ndarray, phase: np.ndarray | None) -> np.ndarray:
    """Multiply complex IQ ``(chirp, tx, rx, sample)`` by the ``(tx, rx)`` phase factors (in place if
    writable); returns ``iq``. ``phase=None`` is a no-op."""
    if phase is None:
        return iq
    iq *= phase[None, :, :, None].astype(iq.dtype)
    return iq
