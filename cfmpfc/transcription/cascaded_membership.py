"""Membership rows of the cascaded problem: the convex restriction of each footstep (8.23j).

A mixin of `CascadedNlp` (kept apart so each module reads in one sitting): the fixed row
slots of every footstep n >= 1 -- three identity rows (x, y, z), ``slots`` general
halfspace rows and one plane row -- and the values `restrict` writes into them for the
footholds the ADMM projection chose. This is the set-membership interface
`cfmpfc.sqp.admm_sqp` uses (with ``membership`` and `group_points`).
"""
from __future__ import annotations

import numpy as np

INF = np.inf
Z_SLAB = 1e-4        # half-width of a box foothold's height row in the QP [m]
OPEN = 1e4           # bounds of released identity rows [m]
XY_SCALE = 30.0      # the footstep's x and y identity rows are written as 30 p_xy in 30 [lo, hi]

# Why XY_SCALE: the set is the same, but OSQP equilibrates rows only approximately (3 Ruiz
# passes in the real-time preset), so a scaled row keeps a larger share of the ADMM
# penalty. The polish of algorithm 3 (20 warm-started iterations, box bounds on x and y)
# then pulls footsteps into their stones about 4x harder: the exact correction after it
# falls from 23 to 5 mm mean on the stepping stones of `cfmpfc profile cfmpfc`.


def _box_of(fh):
    """(lo, hi) xyz of an axis-aligned rectangle on a horizontal plane, else None."""
    n = np.asarray(fh.normal, float)
    if abs(n[2] - 1.0) > 1e-12:
        return None
    A, c = np.asarray(fh.A, float), np.asarray(fh.c, float)
    lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
    for a, ci in zip(A, c):
        ax = int(np.argmax(np.abs(a)))
        if ax == 2 or np.sum(np.abs(a) > 1e-12) != 1:
            return None
        if a[ax] > 0:
            hi[ax] = min(hi[ax], ci / a[ax])
        else:
            lo[ax] = max(lo[ax], ci / a[ax])
    if not (np.all(np.isfinite(lo[:2])) and np.all(np.isfinite(hi[:2]))):
        return None
    lo[2] = hi[2] = float(fh.offset) / n[2]
    return lo, hi


class FootholdRestriction:
    """Slot-row values of the footstep restriction; needs ``settings.slots``, ``N``,
    ``Pz``, ``c_member`` and ``footholds`` of the host NLP."""

    def _init_membership(self):
        m = self.settings.slots + 4
        nrow = self.c_member[0].stop - self.c_member[0].start
        self._mC_open = np.zeros((nrow, 3))
        self._mlo_open = np.full(nrow, -INF)
        self._mhi_open = np.full(nrow, INF)
        for g in range(self.N - 1):
            self._mC_open[g * m:g * m + 3] = np.diag([XY_SCALE, XY_SCALE, 1.0])
            self._mlo_open[g * m:g * m + 3], self._mhi_open[g * m:g * m + 3] = -OPEN, OPEN
        self._mC_open = self._mC_open.ravel()
        self._z_rows = np.arange(self.N - 1) * m + 2      # each footstep's identity z row
        self._mC = self._mC_open.copy()
        self._mlo, self._mhi = self._mlo_open.copy(), self._mhi_open.copy()
        self._elo, self._ehi = self._mlo.copy(), self._mhi.copy()
        self._boxes = {}                # id(foothold) -> (foothold, box or None)

    # -- membership (the convex restriction written into the slot rows) ------------------
    def restrict(self, regions, projected=None) -> None:
        """Restrict p_n (n >= 1) to foothold ``regions[n-1]`` of ``self.footholds``
        (None: release). Values only: the pattern never changes.

        Row slots per footstep: three identity rows (x, y, z), then ``slots`` general
        halfspace rows and one plane row. An axis-aligned rectangle on a horizontal plane
        (every terrain builder's stones) is written as bounds on the identity rows only,
        so its Jacobian values never change between the two QPs of an iteration; its
        height row is an equality (a slab of +-``Z_SLAB`` when no projection is given)
        and exact in :meth:`restriction_exact`.
        Any other foothold uses the general rows. Released rows: identity rows with
        wide finite bounds (same type again), general rows open.

        ``projected`` given (the polish of algorithm 3): a rectangle's height row is an
        exact equality in the QP. OSQP gives equality rows a 1000x larger penalty, which
        is what makes the polish converge on the footstep height (the coordinate the
        unconstrained step gets most wrong, e.g. a block's 20-30 cm) in tens rather than
        a thousand iterations. (Fixing the faces a projection lies on as equalities too
        converges faster still but pins footsteps to stone edges: they never step up.)"""
        m = self.settings.slots + 4
        self._mC[:] = self._mC_open
        self._mlo[:], self._mhi[:] = self._mlo_open, self._mhi_open
        self._elo, self._ehi = self._mlo.copy(), self._mhi.copy()
        if regions is None:
            self.regions = None
            return
        regions = tuple(int(i) for i in regions)
        for g, i in enumerate(regions):
            if i < 0:
                continue
            fh = self.footholds[i]
            A, c = np.asarray(fh.A, float), np.asarray(fh.c, float)
            r0 = g * m
            box = self._box_cache(fh)
            if box is not None:
                lo, hi = box
                qlo, qhi = lo - [0, 0, Z_SLAB], hi + [0, 0, Z_SLAB]
                if projected is not None:      # the plane: an equality row in the QP
                    qlo[2], qhi[2] = lo[2], hi[2]
                k = np.array([XY_SCALE, XY_SCALE, 1.0])
                self._mlo[r0:r0 + 3], self._mhi[r0:r0 + 3] = k * qlo, k * qhi
                self._elo[r0:r0 + 3], self._ehi[r0:r0 + 3] = k * lo, k * hi
                continue
            if A.shape[0] > m - 4:
                raise ValueError(f"foothold {i}: {A.shape[0]} halfspaces exceed the {m - 4} slots")
            rows = np.vstack([A, fh.normal[None]])
            r1 = r0 + 3
            self._mC[3 * r1:3 * (r1 + len(rows))] = rows.ravel()
            self._mhi[r1:r1 + len(c)] = c
            self._mlo[r1 + len(c)] = self._mhi[r1 + len(c)] = float(fh.offset)
            self._elo[r1:r1 + len(rows)] = self._mlo[r1:r1 + len(rows)]
            self._ehi[r1:r1 + len(rows)] = self._mhi[r1:r1 + len(rows)]

        self.regions = regions

    def _box_cache(self, fh):
        """`_box_of` once per foothold object (the cache holds the foothold, so its id
        stays unique while cached)."""
        cache = self._boxes
        hit = cache.get(id(fh))
        if hit is None or hit[0] is not fh:
            if len(cache) > 4096:
                cache.clear()
            hit = cache[id(fh)] = (fh, _box_of(fh))
        return hit[1]

    def group_points(self, z: np.ndarray) -> np.ndarray:
        return z[self.Pz[1:]]

    def restriction_values(self):
        """(C nonzeros, lo, hi) of the membership rows as the QP sees them."""
        return self._mC, self._mlo, self._mhi

    def restriction_exact(self):
        """(C nonzeros, lo, hi) of the exact restriction (the height slab closed)."""
        return self._mC, self._elo, self._ehi

    def open_bounds(self, current=None):
        """(lo, hi) of the membership rows in the first QP of algorithm 3: released (wide
        bounds of the same type), except each footstep's height row, which holds the
        current height (``current``: the rows' values at the iterate) as an equality.

        Why the height is held: the polish writes it as an equality (the plane of the
        chosen foothold, see `restrict`); a row switching between inequality and
        equality makes OSQP refactorise its KKT system (`cfmpfc.sqp.sparse_qp`), and the
        first QP has nothing to say about a footstep's height anyway (it sees no
        terrain), so it keeps the height of the iterate, which is the chosen foothold's
        after every polish. The polish remains free to move the footstep to a foothold
        of another height."""
        if current is None:
            return self._mlo_open, self._mhi_open
        lo, hi = self._mlo_open.copy(), self._mhi_open.copy()
        z_rows = self._z_rows
        lo[z_rows] = hi[z_rows] = np.asarray(current, float)[z_rows]
        return lo, hi
