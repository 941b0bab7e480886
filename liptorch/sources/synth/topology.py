"""Synthetic speaker: the fixed mesh topology (grid, triangles, contour paths) and grid vertices."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .mouth import MouthGeometry
from .params import (
    CAVITY_SEGMENTS, CONTOUR_STRIDE, H_RANGE_MM, LIP_SEGMENTS, MOUTH_STEPS, N_FACE_ABOVE, N_FACE_BELOW,
    N_SIDE, THETA_MAX_DEG,
)
from .texture import mouth_columns


# --------------------------------------------------------------------------- the fixed mesh topology
@dataclass(frozen=True, eq=False)
class GridTopology:
    """The structured grid shared by every synthetic face (all speakers, all articulations).

    nt columns (N_SIDE face columns | the mouth columns x ∈ [0, 1] | N_SIDE face columns) × ns
    rows (face below, lower lip O→E, cavity, upper lip E→O, face above).  Outside the open mouth
    (x ∉ (0, 1)) the lip and cavity rows collapse onto row ``j_lip_l``.  Grid index g = column ·
    ns + row; ``used`` (V,) are the grid indices of the mesh vertices (sorted), ``mesh_of_grid``
    (nt·ns,) the mesh index of each grid index (−1: collapsed away), ``remap`` (nt, ns) the grid
    index each grid point is merged into.
    """

    x_all: np.ndarray
    km: np.ndarray
    interior: np.ndarray
    mouth_cols: np.ndarray
    nt: int
    ns: int
    j_lip_l: int
    j_cav: int
    j_lip_u: int
    j_top: int
    remap: np.ndarray
    used: np.ndarray
    mesh_of_grid: np.ndarray
    faces: np.ndarray
    lip_mask: np.ndarray
    lip_inside_mask: np.ndarray
    cavity_mask: np.ndarray


def _readonly(*arrays):
    for a in arrays:
        a.flags.writeable = False


@functools.lru_cache(maxsize=1)
def grid_topology() -> GridTopology:
    xm, km = mouth_columns()
    x_all = np.concatenate([np.full(N_SIDE, -1.0), xm, np.full(N_SIDE, 2.0)])
    nt = len(x_all)
    interior = (x_all > 0) & (x_all < 1)
    mouth_cols = (x_all >= 0) & (x_all <= 1)
    n_lip = sum(LIP_SEGMENTS) + 1
    j_lip_l = N_FACE_BELOW
    j_cav = j_lip_l + n_lip
    j_lip_u = j_cav + sum(CAVITY_SEGMENTS)
    j_top = j_lip_u + n_lip
    ns = j_top + N_FACE_ABOVE
    # labels per (column, row)
    m_idx = LIP_SEGMENTS[0] + LIP_SEGMENTS[1]
    lab_lip = np.zeros((nt, ns), bool)
    lab_in = np.zeros((nt, ns), bool)
    lab_cav = np.zeros((nt, ns), bool)
    lab_lip[mouth_cols, j_lip_l:j_cav] = True
    lab_lip[mouth_cols, j_lip_u:j_top] = True
    lab_in[interior, j_lip_l + m_idx + 1:j_cav] = True
    lab_in[interior, j_lip_u:j_top - m_idx - 1] = True
    lab_cav[interior, j_cav:j_lip_u] = True
    # triangles of the structured grid; collapsed blocks map onto one vertex
    idx = np.arange(nt * ns).reshape(nt, ns)
    remap = idx.copy()
    remap[~interior, j_lip_l:j_top] = idx[~interior, j_lip_l][:, None]
    a, b = remap[:-1, :-1].ravel(), remap[1:, :-1].ravel()
    c, d = remap[1:, 1:].ravel(), remap[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    good = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    tris = tris[good]
    used, inverse = np.unique(tris, return_inverse=True)
    mesh_of_grid = np.full(nt * ns, -1, dtype=np.int64)
    mesh_of_grid[used] = np.arange(len(used))
    topo = GridTopology(x_all=x_all, km=km, interior=interior, mouth_cols=mouth_cols, nt=nt, ns=ns,
                     j_lip_l=j_lip_l, j_cav=j_cav, j_lip_u=j_lip_u, j_top=j_top, remap=remap, used=used,
                     mesh_of_grid=mesh_of_grid, faces=inverse.reshape(-1, 3).astype(np.int64),
                     lip_mask=lab_lip.ravel()[used], lip_inside_mask=lab_in.ravel()[used],
                     cavity_mask=lab_cav.ravel()[used])
    _readonly(topo.x_all, topo.km, topo.interior, topo.mouth_cols, topo.remap, topo.used, topo.mesh_of_grid,
              topo.faces, topo.lip_mask, topo.lip_inside_mask, topo.cavity_mask)
    return topo


@functools.lru_cache(maxsize=64)
def contour_columns(k_inset: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid columns of the outer contour points (every CONTOUR_STRIDE-th mouth step, 0 … 180) and
    of the inner ones (k_inset … 180 − k_inset, symmetric about the middle step 90)."""
    topo = grid_topology()
    col_of_k = {int(k): N_SIDE + i for i, k in enumerate(topo.km) if k >= 0}
    ks_outer = np.arange(0, MOUTH_STEPS + 1, CONTOUR_STRIDE)
    if ks_outer[-1] != MOUTH_STEPS:
        ks_outer = np.append(ks_outer, MOUTH_STEPS)
    half = MOUTH_STEPS // 2
    ks_inner = np.unique(np.concatenate([[k_inset], np.arange(half, k_inset, -CONTOUR_STRIDE),
                                         np.arange(half, MOUTH_STEPS - k_inset, CONTOUR_STRIDE),
                                         [MOUTH_STEPS - k_inset]]))
    cols = (np.array([col_of_k[int(k)] for k in ks_outer]), np.array([col_of_k[int(k)] for k in ks_inner]))
    _readonly(*cols)
    return cols


def contour_rows(topo: GridTopology) -> dict[str, int]:
    """The grid row of each contour path (outer/inner, upper/lower) in ``topo``."""
    m_idx = LIP_SEGMENTS[0] + LIP_SEGMENTS[1]
    return {"outer_upper": topo.j_top - 1, "outer_lower": topo.j_lip_l,
            "inner_upper": topo.j_top - 1 - m_idx, "inner_lower": topo.j_lip_l + m_idx}


def contour_paths(k_inset: int) -> dict[str, np.ndarray]:
    """The four contour vertex paths ``{key: (n,) int64}`` (mesh indices) for this inner inset.

    Outer paths: the vermilion border vertices, right corner (−x) → left corner, the corner
    vertices shared.  Inner paths: the lip margin vertices between the inner corners; at the
    inner corners the margins coincide and both paths use the upper margin's vertex.
    """
    topo = grid_topology()
    cols_outer, cols_inner = contour_columns(k_inset)
    rows = contour_rows(topo)
    out = {}
    for key, row in rows.items():
        cols = cols_outer if key.startswith("outer") else cols_inner
        out[key] = topo.mesh_of_grid[topo.remap[cols, row]]
    out["inner_lower"][[0, -1]] = out["inner_upper"][[0, -1]]
    if any((p < 0).any() for p in out.values()):  # cannot happen: every contour vertex is in a triangle
        raise RuntimeError("synthetic face: a contour vertex is not a mesh vertex")
    return out


def grid_vertices(m: MouthGeometry) -> np.ndarray:
    """(nt, ns, 3) float64 grid points of the face of ``m`` (its speaker and articulation), mm."""
    topo = grid_topology()
    hlo, hhi = H_RANGE_MM
    nt, ns = topo.nt, topo.ns
    j_lip_l, j_cav, j_lip_u, j_top = topo.j_lip_l, topo.j_cav, topo.j_lip_u, topo.j_top
    interior, mouth_cols, x_all = topo.interior, topo.mouth_cols, topo.x_all
    th_max = math.radians(THETA_MAX_DEG)
    xm = x_all[N_SIDE:nt - N_SIDE]
    theta = np.concatenate([np.linspace(-th_max, -m.alpha, N_SIDE + 1)[:-1], m.theta(xm),
                            np.linspace(m.alpha, th_max, N_SIDE + 1)[1:]])
    # border heights per column (collapsed columns: the corner height)
    hc = m.corner_lift
    h_ou = np.full(nt, hc)
    h_ol = np.full(nt, hc)
    hs = m.heights(xm)
    h_ou[mouth_cols], h_ol[mouth_cols] = hs["outer_upper"], hs["outer_lower"]
    h_ou[~interior] = h_ol[~interior] = hc  # exact at the corners
    rho = np.empty((nt, ns))
    h = np.empty((nt, ns))
    # face below / above
    fb = np.arange(N_FACE_BELOW) / N_FACE_BELOW
    h[:, :j_lip_l] = hlo + (h_ol[:, None] - hlo) * fb[None]
    fa = np.arange(1, N_FACE_ABOVE + 1) / N_FACE_ABOVE
    h[:, j_top:] = h_ou[:, None] + (hhi - h_ou[:, None]) * fa[None]
    for sl in (slice(0, j_lip_l), slice(j_top, ns)):
        rho[:, sl] = m.face_r(theta[:, None], h[:, sl])
    # collapsed columns: every lip / cavity vertex at the corner line
    rho_c = m.face_r(theta[~interior], hc)
    rho[~interior, j_lip_l:j_top] = rho_c[:, None]
    h[~interior, j_lip_l:j_top] = hc
    # mouth columns
    fr = m.section_frame(x_all[interior])
    m.check(fr)
    rl, hl = m.lip_section(fr, "lower")
    ru, hu = m.lip_section(fr, "upper")
    nfl, nwall, nceil = CAVITY_SEGMENTS
    rb = fr["rho_back"][:, None]
    floor_u = np.linspace(0, 1, nfl + 1)[1:][None]
    wall_u = np.linspace(0, 1, nwall + 2)[1:-1][None]
    ceil_u = np.linspace(0, 1, nceil + 1)[:-1][None]
    r_cav = np.concatenate([rl[:, -1:] + (rb - rl[:, -1:]) * floor_u, np.broadcast_to(rb, (len(rb), nwall)),
                            rb + (ru[:, -1:] - rb) * ceil_u], 1)
    h_cav = np.concatenate([np.broadcast_to(hl[:, -1:], (len(rb), nfl)), hl[:, -1:] + (hu[:, -1:] - hl[:, -1:]) * wall_u,
                            np.broadcast_to(hu[:, -1:], (len(rb), nceil))], 1)
    rho[interior, j_lip_l:j_cav], h[interior, j_lip_l:j_cav] = rl, hl
    rho[interior, j_cav:j_lip_u], h[interior, j_cav:j_lip_u] = r_cav, h_cav
    rho[interior, j_lip_u:j_top], h[interior, j_lip_u:j_top] = ru[:, ::-1], hu[:, ::-1]
    out = np.empty((nt, ns, 3))
    out[..., 0] = rho * np.sin(theta)[:, None]
    out[..., 1] = h
    out[..., 2] = rho * np.cos(theta)[:, None]
    return out
