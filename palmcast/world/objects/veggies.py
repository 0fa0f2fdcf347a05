"""``veggies``: a chopping board with free vegetable pieces on it (joint roles ``piece0..N−1``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from palmcast.world.objects.builder import BOX, CYLINDER, Builder, panel_box
from palmcast.world.objects.common import RGBA, Finish, ObjectError, Placement, check_positive

__all__ = ["VeggiesParams", "build_veggies"]


@dataclass(frozen=True)
class VeggiesParams:
    """A chopping board with ``n_pieces`` free vegetable pieces (small boxes and cylinders) on it."""

    board_size: tuple[float, float] = (0.34, 0.24)
    board_thickness: float = 0.018
    board: Finish = Finish((0.78, 0.60, 0.38, 1.0))
    n_pieces: int = 5
    piece_size: float = 0.018
    piece_mass: float = 0.01
    piece_rgba: tuple[RGBA, ...] = (
        (0.95, 0.45, 0.08, 1.0),
        (0.30, 0.65, 0.15, 1.0),
        (0.85, 0.15, 0.12, 1.0),
        (0.95, 0.85, 0.25, 1.0),
    )
    spread: float = 0.05  # half-extent (m) of the cluster the pieces are laid out in

    def __post_init__(self) -> None:
        check_positive(self, ("board_thickness", "piece_size", "piece_mass", "spread"))
        if not 1 <= self.n_pieces <= 16:
            raise ObjectError(f"VeggiesParams.n_pieces={self.n_pieces}; valid: 1..16")
        if not self.piece_rgba:
            raise ObjectError("VeggiesParams.piece_rgba must hold at least one colour")


def build_veggies(b: Builder, pl: Placement, p: VeggiesParams) -> None:
    """The board (body ``base``, site ``board``) and the free pieces (bodies and sites ``piece<i>``)."""
    bw, bd = p.board_size
    th = p.board_thickness
    base = b.body(b.spec.worldbody, "base", (pl.x, pl.y, pl.z), pl.quat())
    panel_box(
        b,
        base,
        "board",
        (-bw / 2, -bd / 2, 0.0),
        (bw / 2, bd / 2, th),
        p.board.rgba,
        p.board.material,
    )
    b.site(base, "board", (0.0, 0.0, th))
    # pieces on a deterministic jittered grid inside ±spread around the board centre
    n = p.n_pieces
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    for k in range(n):
        i, j = divmod(k, cols)
        lx = (j - (cols - 1) / 2) * (2 * p.spread / max(cols, 1)) + 0.006 * np.sin(3.1 * k)
        ly = (i - (rows - 1) / 2) * (2 * p.spread / max(rows, 1)) + 0.006 * np.cos(2.3 * k)
        s = p.piece_size
        world = pl.to_world(np.array([lx, ly, th + s]))
        yaw = pl.yaw + 0.7 * k
        body = b.body(
            b.spec.worldbody, f"piece{k}", world, (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        )
        b.free_joint(body, f"piece{k}", f"piece{k}")
        rgba = p.piece_rgba[k % len(p.piece_rgba)]
        if k % 2 == 0:
            b.geom(
                body, f"piece{k}_geom", BOX, (s, s * 0.8, s * 0.9), rgba=rgba, mass=p.piece_mass
            )
        else:
            b.geom(body, f"piece{k}_geom", CYLINDER, (s, s * 0.9), rgba=rgba, mass=p.piece_mass)
        b.site(body, f"piece{k}", (0.0, 0.0, 0.0))
