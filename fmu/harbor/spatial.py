"""Spatial indexes over polygon edges, numpy only: what keeps harbour checks near-linear.

:func:`close_pairs` finds pairs of nearby segments through a uniform grid over edge pieces,
refined where it is crowded; :class:`RowIndex` buckets edges in horizontal rows for
point-in-polygon parity; :class:`EdgeGrid` is a stack of grids of edge ids that the collision
layer queries for the edges near the hull. Budgets and figures: docs/reliability.md.
"""

from __future__ import annotations

import math

import numpy as np


def close_pairs(a_starts: np.ndarray, a_vectors: np.ndarray, b_starts: np.ndarray, b_vectors: np.ndarray,
                pad: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), unique and sorted, of segments ``a[i]`` and ``b[j]`` whose bounding boxes
    grown by ``pad`` overlap: a superset of the pairs closer than ``pad``. Near-linear (a uniform grid
    refined where it is crowded); memory O(segments + pairs). Points are segments with zero vectors.
    Passing the same arrays twice gives each pair once, with i <= j."""
    same = a_starts is b_starts and a_vectors is b_vectors
    lengths = np.hypot(*b_vectors.T) if same else np.concatenate([np.hypot(*a_vectors.T), np.hypot(*b_vectors.T)])
    cell = max(float(lengths.sum()) / max(1, len(lengths)), 4.0 * pad, _TINY)
    lo_a, hi_a, ia = _piece_boxes(a_starts, a_vectors, cell, pad)
    lo_b, hi_b, ib = (lo_a, hi_a, ia) if same else _piece_boxes(b_starts, b_vectors, cell, pad)
    if not len(lo_a) or not len(lo_b):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    origin = np.minimum(lo_a.min(0), lo_b.min(0))
    pa, pb = _box_pairs(lo_a, hi_a, lo_b, hi_b, origin, cell, None, 0, same)
    i, j = ia[pa], ib[pb]
    if same:
        i, j = np.minimum(i, j), np.maximum(i, j)
    code = np.sort(i * np.int64(len(b_starts)) + j)
    code = code[np.r_[True, code[1:] != code[:-1]]] if len(code) else code
    return code // len(b_starts), code % len(b_starts)


_TINY = 1e-300
_CROWDED = 2048  # pairs in one grid cell above which the cell is refined 4 x 4
_MAX_DEPTH = 12


def _piece_boxes(starts: np.ndarray, vectors: np.ndarray, cell: float, pad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (lo, hi) of the segments cut into pieces no longer than ``cell``, and each piece's segment."""
    pieces = np.maximum(1, np.ceil(np.hypot(*vectors.T) / cell)).astype(np.int64)
    owner = np.repeat(np.arange(len(starts)), pieces)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    n = pieces[owner][:, None]
    p, q = starts[owner] + vectors[owner] * (k[:, None] / n), starts[owner] + vectors[owner] * ((k[:, None] + 1) / n)
    return np.minimum(p, q) - pad, np.maximum(p, q) + pad, owner


def _cell_span(lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, cell: float,
               window: int | None) -> tuple[np.ndarray, np.ndarray]:
    """First and last cell indices (K, 2) covered by each box; clipped to [0, window) if given.
    ``floor((x - origin) / cell)`` is monotone in x, so a point of a box maps into the box's span."""
    i0 = np.floor((lo - origin) / cell).astype(np.int64)
    i1 = np.floor((hi - origin) / cell).astype(np.int64)
    if window is not None:
        i0, i1 = np.clip(i0, 0, window - 1), np.clip(i1, 0, window - 1)
    return i0, i1


def cell_entries(i0: np.ndarray, i1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expand index spans (K, 2) into (box, cell (M, 2)) rows, one per covered cell."""
    w = i1 - i0 + 1
    count = w[:, 0] * w[:, 1]
    box = np.repeat(np.arange(len(i0)), count)
    local = np.arange(len(box)) - np.repeat(np.cumsum(count) - count, count)
    wx = w[box, 0]
    return box, np.column_stack([i0[box, 0] + local % wx, i0[box, 1] + local // wx])


def _keys(cells: np.ndarray, lo: np.ndarray, ny: int) -> np.ndarray:
    return (cells[:, 0] - lo[0]) * ny + (cells[:, 1] - lo[1])


def _box_pairs(lo_a, hi_a, lo_b, hi_b, origin, cell, window, depth, same):  # noqa: ANN001, ANN202 (internal)
    """Pairs (piece of a, piece of b) with overlapping boxes, possibly repeated; with ``same`` (a is b)
    only one of (p, q) and (q, p). A pair is kept in the cell holding the low corner of the boxes'
    overlap, which removes most repeats between cells."""
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if len(lo_a) * len(lo_b) <= _CROWDED or depth >= _MAX_DEPTH:
        pa, pb = np.divmod(np.arange(len(lo_a) * len(lo_b)), len(lo_b))
        if same:
            pa, pb = pa[pa < pb], pb[pa < pb]
        return _overlapping(lo_a, hi_a, lo_b, hi_b, pa, pb)
    a0, a1 = _cell_span(lo_a, hi_a, origin, cell, window)
    box_a, cells_a = cell_entries(a0, a1)
    if same:
        box_b, cells_b = box_a, cells_a
    else:
        b0, b1 = _cell_span(lo_b, hi_b, origin, cell, window)
        box_b, cells_b = cell_entries(b0, b1)
    low = np.minimum(cells_a.min(0), cells_b.min(0))
    ny = int(max(cells_a[:, 1].max(), cells_b[:, 1].max()) - low[1] + 1)
    key_a = _keys(cells_a, low, ny)
    order_a = np.argsort(key_a, kind="stable")
    key_a, box_a = key_a[order_a], box_a[order_a]
    if same:
        key_b, box_b = key_a, box_a
    else:
        key_b = _keys(cells_b, low, ny)
        order_b = np.argsort(key_b, kind="stable")
        key_b, box_b = key_b[order_b], box_b[order_b]
    first = np.arange(1, len(key_a) + 1) if same else np.searchsorted(key_b, key_a, "left")
    last = np.searchsorted(key_b, key_a, "right")
    keys, inverse, count_a = np.unique(key_a, return_inverse=True, return_counts=True)
    b_first, b_last = np.searchsorted(key_b, keys, "left"), np.searchsorted(key_b, keys, "right")
    a_first = np.cumsum(count_a) - count_a
    count_b = b_last - b_first
    crowded = count_a * count_b > (2 * _CROWDED if same else _CROWDED)
    out_a, out_b = [], []
    n = (last - first) * ~crowded[inverse]
    if n.sum():
        rows = np.repeat(np.arange(len(key_a)), n)
        pa, pb = box_a[rows], box_b[first[rows] + np.arange(len(rows)) - np.repeat(np.cumsum(n) - n, n)]
        corner = _cell_span(np.maximum(lo_a[pa], lo_b[pb]), np.maximum(lo_a[pa], lo_b[pb]), origin, cell, window)[0]
        at_corner = _keys(corner, low, ny) == key_a[rows]
        pa, pb = _overlapping(lo_a, hi_a, lo_b, hi_b, pa[at_corner], pb[at_corner])
        out_a.append(pa)
        out_b.append(pb)
    for g in np.flatnonzero(crowded):  # refine a crowded cell into 4 x 4 sub-cells
        key = keys[g]
        ia, ib = box_a[a_first[g]:a_first[g] + count_a[g]], box_b[b_first[g]:b_last[g]]
        corner = origin + cell * (np.array([key // ny, key % ny]) + low)
        pa, pb = _box_pairs(lo_a[ia], hi_a[ia], lo_b[ib], hi_b[ib], corner, cell / 4, 4, depth + 1, same)
        out_a.append(ia[pa])
        out_b.append(ib[pb])
    return (np.concatenate(out_a), np.concatenate(out_b)) if out_a else empty


def _overlapping(lo_a, hi_a, lo_b, hi_b, pa, pb):  # noqa: ANN001, ANN202 (internal)
    keep = np.all((lo_a[pa] <= hi_b[pb]) & (lo_b[pb] <= hi_a[pa]), axis=1)
    return pa[keep], pb[keep]


_PAIR_CHUNK = 1 << 22  # point-edge pairs per numpy batch in RowIndex.parity


class RowIndex:
    """Edges bucketed in horizontal rows, edge ids per row in CSR form, for crossing-number tests.

    Row height is the mean |dy| of the edges, so an edge lies in about two rows (memory O(edges)).
    An edge can straddle a point's height only if it is in the point's row (``floor((y - y0) / h)``
    is monotone in y), so testing that row's edges gives exactly the parity of :func:`crossings`.
    """

    def __init__(self, starts: np.ndarray, vectors: np.ndarray, owner: np.ndarray | None = None) -> None:
        self.starts, self.vectors = starts, vectors
        self.owner = np.zeros(len(starts), np.int64) if owner is None else np.asarray(owner, np.int64)
        self.rings = int(self.owner.max()) + 1
        y0, y1 = starts[:, 1], starts[:, 1] + vectors[:, 1]
        lo, hi = np.minimum(y0, y1), np.maximum(y0, y1)
        self.origin = float(lo.min())
        self.height = max(float((hi - lo).sum()) / len(starts), float(hi.max() - lo.min()) / len(starts), _TINY)
        r0, r1 = self._row(lo), self._row(hi)
        count = r1 - r0 + 1
        edge = np.repeat(np.arange(len(starts)), count)
        row = np.repeat(r0, count) + np.arange(len(edge)) - np.repeat(np.cumsum(count) - count, count)
        order = np.argsort(row, kind="stable")  # within a row, edges stay in id order
        self.rows, first = np.unique(row[order], return_index=True)
        self.first = np.append(first, len(order))
        self.edges = edge[order]

    def _row(self, y: np.ndarray) -> np.ndarray:
        return np.floor((y - self.origin) / self.height).astype(np.int64)

    def row_edges(self, y: float) -> np.ndarray:
        """Ids of the edges that may straddle height y."""
        k = int(np.searchsorted(self.rows, self._row(np.array(y))))
        if k < len(self.rows) and self.rows[k] == self._row(np.array(y)):
            return self.edges[self.first[k]:self.first[k + 1]]
        return self.edges[:0]

    def parity(self, points: np.ndarray) -> np.ndarray:
        """(N, rings) booleans: odd number of crossings of the ray from each point towards +x per ring."""
        out = np.zeros((len(points), self.rings), dtype=bool)
        if not len(points):
            return out
        r = self._row(points[:, 1])
        k = np.minimum(np.searchsorted(self.rows, r), len(self.rows) - 1)
        n = np.where(self.rows[k] == r, self.first[k + 1] - self.first[k], 0)
        total = np.cumsum(n)
        start = 0
        while start < len(points):  # batches of about _PAIR_CHUNK pairs (memory bound)
            stop = max(start + 1, int(np.searchsorted(total, (total[start - 1] if start else 0) + _PAIR_CHUNK, "right")))
            self._parity_batch(points, k, n, start, min(stop, len(points)), out)
            start = stop
        return out

    def _parity_batch(self, points: np.ndarray, k: np.ndarray, n: np.ndarray, start: int, stop: int, out: np.ndarray) -> None:
        nb = n[start:stop]
        pi = np.repeat(np.arange(start, stop), nb)
        e = self.edges[np.repeat(self.first[k[start:stop]], nb) + np.arange(len(pi)) - np.repeat(np.cumsum(nb) - nb, nb)]
        ax, ay = self.starts[e, 0], self.starts[e, 1]
        bx, by = ax + self.vectors[e, 0], ay + self.vectors[e, 1]
        px, py = points[pi, 0], points[pi, 1]
        straddles = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
        hit = straddles & (px < x_cross)
        counts = np.bincount(pi[hit] * self.rings + self.owner[e[hit]], minlength=len(points) * self.rings)
        out[start:stop] = (counts.reshape(len(points), self.rings)[start:stop] % 2) == 1


class EdgeGrid:
    """Edges in uniform grids of cell ``base * 4**level`` (level 0 up to the harbor's extent), edge ids
    per occupied cell in CSR form: memory O(edges x levels), about 4 entries per edge and level.

    :meth:`near` returns the sorted ids of every edge within ``r`` of a point (a superset), looking at
    2 x 2 to 4 x 4 cells of the finest level whose cell is at least ``r``.
    """

    def __init__(self, starts: np.ndarray, vectors: np.ndarray, base: float) -> None:
        ends = starts + vectors
        self.origin = np.minimum(starts.min(0), ends.min(0))
        extent = float((np.maximum(starts.max(0), ends.max(0)) - self.origin).max())
        self.cells: list[float] = []
        self._levels: list[tuple[np.ndarray, np.ndarray, np.ndarray, int, int]] = []
        cell = max(float(base), extent / 2**20, _TINY)  # at most 2**20 cells a side
        while True:
            self._add_level(starts, vectors, cell)
            if cell >= extent:
                break
            cell *= 4.0

    def _add_level(self, starts: np.ndarray, vectors: np.ndarray, cell: float) -> None:
        lo, hi, owner = _piece_boxes(starts, vectors, cell, 0.0)
        box, cells = cell_entries(*_cell_span(lo, hi, self.origin, cell, None))
        nx, ny = int(cells[:, 0].max()) + 1, int(cells[:, 1].max()) + 1
        key, edge = cells[:, 0] * ny + cells[:, 1], owner[box]
        order = np.lexsort((edge, key))
        key, edge = key[order], edge[order]
        fresh = np.r_[True, (key[1:] != key[:-1]) | (edge[1:] != edge[:-1])]
        key, edge = key[fresh], edge[fresh]
        keys, first = np.unique(key, return_index=True)
        self.cells.append(cell)
        self._levels.append((keys, np.append(first, len(key)), edge.astype(np.int32 if len(starts) < 2**31 else np.int64), nx, ny))

    @property
    def entries(self) -> int:
        return sum(len(level[2]) for level in self._levels)

    def near(self, x: float, y: float, r: float, level: int | None = None) -> np.ndarray:
        """Sorted ids of the edges whose bounding box meets the square [x - r, x + r] x [y - r, y + r]."""
        if level is None:
            level = min(int(np.searchsorted(self.cells, r)), len(self.cells) - 1)
        cell = self.cells[level]
        keys, first, ids, nx, ny = self._levels[level]
        ox, oy = self.origin
        i0, i1 = max(0, math.floor((x - r - ox) / cell)), min(nx - 1, math.floor((x + r - ox) / cell))
        j0, j1 = max(0, math.floor((y - r - oy) / cell)), min(ny - 1, math.floor((y + r - oy) / cell))
        if i0 > i1 or j0 > j1:
            return ids[:0]
        want = (np.arange(i0, i1 + 1)[:, None] * ny + np.arange(j0, j1 + 1)).ravel()
        k = np.minimum(np.searchsorted(keys, want), len(keys) - 1)
        k = k[keys[k] == want]
        if len(k) == 1:
            return ids[first[k[0]]:first[k[0] + 1]]
        if not len(k):
            return ids[:0]
        out = np.sort(np.concatenate([ids[first[j]:first[j + 1]] for j in k.tolist()]))
        keep = np.empty(len(out), dtype=bool)
        keep[0] = True
        np.not_equal(out[1:], out[:-1], out=keep[1:])
        return out[keep]
