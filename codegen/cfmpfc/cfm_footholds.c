/* Footholds in C: validation and geometry (cfmpfc.terrain.ConvexFoothold, FootholdSet),
 * the candidates near the stance foot (CfMpfc._candidates), the packed data of the
 * projection kernel (footstep_projection.c, FootholdSet.projection_data), the
 * membership rows (cascaded_membership.FootholdRestriction.restrict) and the terrain's
 * box distance (reference.TerrainDistance). Same arithmetic, in the same order, as the
 * Python it names. */
#include <math.h>
#include <string.h>
#include "cfm_internal.h"

int cfmpfc_project_footsteps(const int *ib, const double *db, int P, const double *Q,
                             int use_terrain, double fallback_z, double *out, int *idx);

#define TOL 1e-9                          /* cfmpfc.terrain.foothold._TOL */
#define MAXPTS (CFM_SLOTS * (CFM_SLOTS - 1) / 2)

static double clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* _polygon_from_halfspaces: feasible pairwise intersections sorted by angle about their
 * mean (numpy's argsort of so few values is an insertion sort: stable), repeats merged. */
static int polygon(const double *A2, const double *c2, int m, double *vert, int *nverts) {
  double px[MAXPTS], py[MAXPTS], ang[MAXPTS];
  int order[MAXPTS], np_ = 0;
  for (int i = 0; i < m; ++i)
    for (int j = i + 1; j < m; ++j) {
      double det = A2[2 * i] * A2[2 * j + 1] - A2[2 * i + 1] * A2[2 * j];
      if (!(fabs(det) > 1e-12)) continue;
      double x = (c2[i] * A2[2 * j + 1] - A2[2 * i + 1] * c2[j]) / det;
      double y = (A2[2 * i] * c2[j] - c2[i] * A2[2 * j]) / det;
      int ok = 1;
      for (int r = 0; r < m && ok; ++r) ok = x * A2[2 * r] + y * A2[2 * r + 1] <= c2[r] + 1e-9;
      if (ok) { px[np_] = x; py[np_] = y; ++np_; }
    }
  int n = np_;
  if (n >= 3) {
    double cx = 0.0, cy = 0.0;
    for (int k = 0; k < n; ++k) { cx += px[k]; cy += py[k]; }
    cx /= n; cy /= n;
    for (int k = 0; k < n; ++k) { ang[k] = atan2(py[k] - cy, px[k] - cx); order[k] = k; }
    for (int k = 1; k < n; ++k) {               /* stable insertion sort by angle */
      int o = order[k], j = k - 1;
      while (j >= 0 && ang[order[j]] > ang[o]) { order[j + 1] = order[j]; --j; }
      order[j + 1] = o;
    }
    double sx[MAXPTS], sy[MAXPTS];
    for (int k = 0; k < n; ++k) { sx[k] = px[order[k]]; sy[k] = py[order[k]]; }
    int kept = 0;
    for (int k = 0; k < n; ++k) {
      int nx = (k + 1) % n;
      double dx = fabs(sx[nx] - sx[k]), dy = fabs(sy[nx] - sy[k]);
      if ((dx > dy ? dx : dy) > 1e-9) { px[kept] = sx[k]; py[kept] = sy[k]; ++kept; }
    }
    if (kept == 0) { px[0] = sx[0]; py[0] = sy[0]; kept = 1; }
    n = kept;
  }
  if (n < 3 || n > CFM_SLOTS) return -1;
  double area = 0.0;
  for (int k = 0; k < n; ++k) {
    int nx = (k + 1) % n;
    area += px[k] * py[nx] - px[nx] * py[k];
  }
  if (area <= 1e-12) return -1;
  for (int k = 0; k < n; ++k) { vert[2 * k] = px[k]; vert[2 * k + 1] = py[k]; }
  *nverts = n;
  return 0;
}

/* ConvexFoothold.__post_init__ and _box_of; 0 ok, -1 non-finite, -2 too many rows, -3 degenerate */
int cfm_foothold_prepare(cfm_foothold *f, const double *n, double b, int rows, const double *A,
                         const double *c) {
  memset(f, 0, sizeof(*f));
  f->rows = rows;
  if (rows > CFM_SLOTS) return -2;
  if (rows < 3) return -3;
  if (!isfinite(n[0]) || !isfinite(n[1]) || !isfinite(n[2]) || !isfinite(b)) return -1;
  for (int i = 0; i < 3 * rows; ++i) if (!isfinite(A[i])) return -1;
  for (int i = 0; i < rows; ++i) if (!isfinite(c[i])) return -1;
  double nn = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  if (nn < TOL) return -3;
  for (int k = 0; k < 3; ++k) f->n[k] = n[k] / nn;
  f->b = b / nn;
  if (f->n[2] < 0) { for (int k = 0; k < 3; ++k) f->n[k] = -f->n[k]; f->b = -f->b; }
  if (f->n[2] < 0.1) return -3;
  for (int i = 0; i < rows; ++i) {
    const double *a = A + 3 * i;
    double rn = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if (rn < TOL) return -3;
    for (int k = 0; k < 3; ++k) f->A[3 * i + k] = a[k] / rn;
    f->c[i] = c[i] / rn;
  }
  f->z0 = f->b / f->n[2];
  f->g[0] = -f->n[0] / f->n[2];
  f->g[1] = -f->n[1] / f->n[2];
  for (int i = 0; i < rows; ++i) {
    const double *a = f->A + 3 * i;
    f->A2[2 * i] = a[0] + a[2] * f->g[0];
    f->A2[2 * i + 1] = a[1] + a[2] * f->g[1];
    f->c2[i] = f->c[i] - a[2] * f->z0;
    double rn = sqrt(f->A2[2 * i] * f->A2[2 * i] + f->A2[2 * i + 1] * f->A2[2 * i + 1]);
    f->r2[2 * i] = f->A2[2 * i] / rn;
    f->r2[2 * i + 1] = f->A2[2 * i + 1] / rn;
    f->rhs2[i] = f->c2[i] / rn;
  }
  if (polygon(f->A2, f->c2, rows, f->vert, &f->nverts)) return -3;
  /* _box_of: an axis-aligned rectangle on a horizontal plane */
  f->is_box = fabs(f->n[2] - 1.0) <= 1e-12;
  for (int k = 0; k < 3; ++k) { f->lo[k] = -INFINITY; f->hi[k] = INFINITY; }
  for (int i = 0; i < rows && f->is_box; ++i) {
    const double *a = f->A + 3 * i;
    int ax = 0, count = 0;
    for (int k = 0; k < 3; ++k) {
      if (fabs(a[k]) > fabs(a[ax])) ax = k;
      if (fabs(a[k]) > 1e-12) ++count;
    }
    if (ax == 2 || count != 1) { f->is_box = 0; break; }
    double v = f->c[i] / a[ax];
    if (a[ax] > 0) { if (v < f->hi[ax]) f->hi[ax] = v; }
    else if (v > f->lo[ax]) f->lo[ax] = v;
  }
  if (f->is_box && !(isfinite(f->lo[0]) && isfinite(f->lo[1]) && isfinite(f->hi[0]) && isfinite(f->hi[1])))
    f->is_box = 0;
  if (f->is_box) f->lo[2] = f->hi[2] = f->b / f->n[2];
  f->ok = 1;
  return 0;
}

/* ConvexFoothold.violation: largest violation in metres (0 inside) */
double cfm_foothold_violation(const cfm_foothold *f, const double *p) {
  double worst = -INFINITY;
  for (int i = 0; i < f->rows; ++i) {
    const double *a = f->A + 3 * i;
    double v = a[0] * p[0] + a[1] * p[1] + a[2] * p[2] - f->c[i];
    if (v > worst) worst = v;
  }
  double plane = fabs(f->n[0] * p[0] + f->n[1] * p[1] + f->n[2] * p[2] - f->b);
  double out = 0.0;
  if (worst > out) out = worst;
  if (plane > out) out = plane;
  return out;
}

/* FootholdSet.near over the valid input footholds: horizontal distance (0 inside),
 * stable order by distance, within the radius, at most max_footholds. */
void cfm_footholds_near(cfm_solver *s, const double *point) {
  double *dist = s->kdb;                  /* scratch: the kernel data is rebuilt afterwards */
  int nvalid = 0;
  for (int i = 0; i < s->nf; ++i) {
    const cfm_foothold *f = &s->fh[i];
    if (!f->ok) continue;
    double best = INFINITY, worst = -INFINITY;
    for (int e = 0; e < f->nverts; ++e) {
      int nx = (e + 1) % f->nverts;
      double a0 = f->vert[2 * e], a1 = f->vert[2 * e + 1];
      double d0 = f->vert[2 * nx] - a0, d1 = f->vert[2 * nx + 1] - a1;
      double t = clip(((point[0] - a0) * d0 + (point[1] - a1) * d1) / (d0 * d0 + d1 * d1), 0.0, 1.0);
      double ex = a0 + t * d0 - point[0], ey = a1 + t * d1 - point[1];
      double len = sqrt(ex * ex + ey * ey);
      if (len < best) best = len;
    }
    for (int r = 0; r < f->rows; ++r) {
      double v = f->r2[2 * r] * point[0] + f->r2[2 * r + 1] * point[1] - f->rhs2[r];
      if (v > worst) worst = v;
    }
    dist[i] = worst <= 0.0 ? 0.0 : best;
    s->cand[nvalid++] = i;
  }
  for (int k = 1; k < nvalid; ++k) {      /* stable sort by distance */
    int o = s->cand[k], j = k - 1;
    while (j >= 0 && dist[s->cand[j]] > dist[o]) { s->cand[j + 1] = s->cand[j]; --j; }
    s->cand[j + 1] = o;
  }
  int nc = 0;
  for (int k = 0; k < nvalid && nc < CFM_MAX_FOOTHOLDS; ++k)
    if (dist[s->cand[k]] <= CFM_FOOTHOLD_RADIUS) s->cand[nc++] = s->cand[k];
  s->nc = nc;
}

static void weight_metric(double *WtW) {  /* _weight_metric(sqrt(weights)) */
  for (int i = 0; i < 9; ++i) WtW[i] = 0.0;
  for (int i = 0; i < 3; ++i) {
    double w = sqrt(cfm_admm_weights[i]);
    WtW[4 * i] = w * w;
  }
}

/* FootholdSet.projection_data of the candidates, packed as footstep_projection._Packed */
void cfm_projection_pack(cfm_solver *s) {
  int k = s->nc, R = 0, E = 0;
  for (int f = 0; f < k; ++f) { R += s->fh[s->cand[f]].rows; E += s->fh[s->cand[f]].nverts; }
  int *ib = s->kib;
  ib[0] = k; ib[1] = R; ib[2] = E;
  int *row_starts = ib + 3, *edge_starts = ib + 3 + (k + 1);
  double *WtW = s->kdb, *z0 = WtW + 9, *g = z0 + k, *M = g + 2 * k, *Minv = M + 4 * k;
  double *WE = Minv + 4 * k, *h0 = WE + 6 * k, *rows = h0 + 2 * k, *rhs = rows + 2 * R;
  double *a = rhs + R, *d = a + 2 * E, *aMd = d + 2 * E, *inv_dMd = aMd + E;
  weight_metric(WtW);
  int r = 0, e = 0;
  for (int i = 0; i < k; ++i) {
    const cfm_foothold *fh = &s->fh[s->cand[i]];
    row_starts[i] = r; edge_starts[i] = e;
    z0[i] = fh->b / fh->n[2];
    g[2 * i] = -fh->n[0] / fh->n[2];
    g[2 * i + 1] = -fh->n[1] / fh->n[2];
    double Em[6] = {1.0, 0.0, 0.0, 1.0, g[2 * i], g[2 * i + 1]};      /* E (3 x 2) row-major */
    double *We = WE + 6 * i, *Mi = M + 4 * i;
    for (int p = 0; p < 2; ++p)
      for (int q = 0; q < 3; ++q)
        We[3 * p + q] = Em[p] * WtW[q] + Em[2 + p] * WtW[3 + q] + Em[4 + p] * WtW[6 + q];
    for (int p = 0; p < 2; ++p)
      for (int q = 0; q < 2; ++q)
        Mi[2 * p + q] = We[3 * p] * Em[q] + We[3 * p + 1] * Em[2 + q] + We[3 * p + 2] * Em[4 + q];
    double det = Mi[0] * Mi[3] - Mi[1] * Mi[2];
    Minv[4 * i] = Mi[3] / det; Minv[4 * i + 1] = -Mi[1] / det;
    Minv[4 * i + 2] = -Mi[2] / det; Minv[4 * i + 3] = Mi[0] / det;
    h0[2 * i] = We[2] * z0[i];
    h0[2 * i + 1] = We[5] * z0[i];
    for (int q = 0; q < fh->rows; ++q, ++r) {
      rows[2 * r] = fh->r2[2 * q]; rows[2 * r + 1] = fh->r2[2 * q + 1]; rhs[r] = fh->rhs2[q];
    }
    for (int q = 0; q < fh->nverts; ++q, ++e) {
      int nx = (q + 1) % fh->nverts;
      a[2 * e] = fh->vert[2 * q]; a[2 * e + 1] = fh->vert[2 * q + 1];
      d[2 * e] = fh->vert[2 * nx] - a[2 * e]; d[2 * e + 1] = fh->vert[2 * nx + 1] - a[2 * e + 1];
      double md0 = Mi[0] * d[2 * e] + Mi[1] * d[2 * e + 1], md1 = Mi[2] * d[2 * e] + Mi[3] * d[2 * e + 1];
      aMd[e] = a[2 * e] * md0 + a[2 * e + 1] * md1;
      double dmd = d[2 * e] * md0 + d[2 * e + 1] * md1;
      inv_dMd[e] = 1.0 / (dmd > 1e-300 ? dmd : 1e-300);
    }
  }
  row_starts[k] = R; edge_starts[k] = E;
}

int cfm_project(cfm_solver *s, const double *points, double *out, int *idx) {
  return cfmpfc_project_footsteps(s->kib, s->kdb, CFM_NG, points, 0, 0.0, out, idx);
}

/* The weighted projection of q onto one foothold (ConvexFoothold.project, the exact
 * membership correction of AdmmSqpSolver._enforce for general footholds). */
int cfm_foothold_project(const cfm_foothold *f, const double *WtW, const double *q, double *out) {
  double Em[6] = {1.0, 0.0, 0.0, 1.0, f->g[0], f->g[1]}, We[6], M[4];
  for (int p = 0; p < 2; ++p)
    for (int c = 0; c < 3; ++c)
      We[3 * p + c] = Em[p] * WtW[c] + Em[2 + p] * WtW[3 + c] + Em[4 + p] * WtW[6 + c];
  for (int p = 0; p < 2; ++p)
    for (int c = 0; c < 2; ++c)
      M[2 * p + c] = We[3 * p] * Em[c] + We[3 * p + 1] * Em[2 + c] + We[3 * p + 2] * Em[4 + c];
  double e0[3] = {-q[0], -q[1], f->z0 - q[2]}, h[2];
  for (int p = 0; p < 2; ++p) h[p] = We[3 * p] * e0[0] + We[3 * p + 1] * e0[1] + We[3 * p + 2] * e0[2];
  double det = M[0] * M[3] - M[1] * M[2];
  if (!(fabs(det) > 0)) return -1;
  double s0 = -(M[3] * h[0] - M[1] * h[1]) / det, s1 = -(-M[2] * h[0] + M[0] * h[1]) / det;
  int inside = 1;
  for (int r = 0; r < f->rows; ++r)
    if (f->A2[2 * r] * s0 + f->A2[2 * r + 1] * s1 > f->c2[r] + 1e-12) inside = 0;
  if (!inside) {
    double best = INFINITY, b0 = s0, b1 = s1;
    for (int e = 0; e < f->nverts; ++e) {
      int nx = (e + 1) % f->nverts;
      double a0 = f->vert[2 * e], a1 = f->vert[2 * e + 1];
      double d0 = f->vert[2 * nx] - a0, d1 = f->vert[2 * nx + 1] - a1;
      double md0 = M[0] * d0 + M[1] * d1, md1 = M[2] * d0 + M[3] * d1;
      double curv = d0 * md0 + d1 * md1;
      double slope = (a0 * M[0] + a1 * M[2]) * d0 + (a0 * M[1] + a1 * M[3]) * d1 + d0 * h[0] + d1 * h[1];
      double t = clip(-slope / (curv > 1e-300 ? curv : 1e-300), 0.0, 1.0);
      double x0 = a0 + t * d0, x1 = a1 + t * d1;
      double v = 0.5 * (x0 * (M[0] * x0 + M[1] * x1) + x1 * (M[2] * x0 + M[3] * x1)) + h[0] * x0 + h[1] * x1;
      if (v < best) { best = v; b0 = x0; b1 = x1; }
    }
    s0 = b0; s1 = b1;
  }
  out[0] = s0; out[1] = s1; out[2] = f->z0 + f->g[0] * s0 + f->g[1] * s1;
  return 0;
}

/* FootholdRestriction._init_membership: released identity rows (30 x, 30 y, z) */
void cfm_membership_init(cfm_solver *s) {
  const int m = CFM_M_ROWS;
  for (int r = 0; r < CFM_N_MEMBER; ++r) {
    s->mlo_open[r] = -INFINITY; s->mhi_open[r] = INFINITY;
    s->mC_open[3 * r] = s->mC_open[3 * r + 1] = s->mC_open[3 * r + 2] = 0.0;
  }
  for (int g = 0; g < CFM_NG; ++g) {
    s->mC_open[3 * (g * m)] = CFM_XY_SCALE;
    s->mC_open[3 * (g * m + 1) + 1] = CFM_XY_SCALE;
    s->mC_open[3 * (g * m + 2) + 2] = 1.0;
    for (int i = 0; i < 3; ++i) { s->mlo_open[g * m + i] = -CFM_OPEN; s->mhi_open[g * m + i] = CFM_OPEN; }
  }
  cfm_restrict(s, NULL);
}

/* FootholdRestriction.restrict(regions, projected=...): NULL releases every group */
void cfm_restrict(cfm_solver *s, const int *regions) {
  const int m = CFM_M_ROWS;
  memcpy(s->mC, s->mC_open, sizeof(s->mC));
  memcpy(s->mlo, s->mlo_open, sizeof(s->mlo));
  memcpy(s->mhi, s->mhi_open, sizeof(s->mhi));
  memcpy(s->elo, s->mlo, sizeof(s->elo));
  memcpy(s->ehi, s->mhi, sizeof(s->ehi));
  if (!regions) { s->have_regions = 0; return; }
  const double k[3] = {CFM_XY_SCALE, CFM_XY_SCALE, 1.0};
  for (int g = 0; g < CFM_NG; ++g) {
    s->regions[g] = regions[g];
    if (regions[g] < 0) continue;
    const cfm_foothold *f = &s->fh[s->cand[regions[g]]];
    int r0 = g * m;
    if (f->is_box) {                      /* bounds on the identity rows, the plane exact */
      for (int i = 0; i < 3; ++i) {
        s->mlo[r0 + i] = k[i] * f->lo[i]; s->mhi[r0 + i] = k[i] * f->hi[i];
        s->elo[r0 + i] = k[i] * f->lo[i]; s->ehi[r0 + i] = k[i] * f->hi[i];
      }
      continue;
    }
    int r1 = r0 + 3, nr = f->rows;
    for (int i = 0; i < nr; ++i) {
      for (int c = 0; c < 3; ++c) s->mC[3 * (r1 + i) + c] = f->A[3 * i + c];
      s->mhi[r1 + i] = f->c[i];
    }
    for (int c = 0; c < 3; ++c) s->mC[3 * (r1 + nr) + c] = f->n[c];
    s->mlo[r1 + nr] = s->mhi[r1 + nr] = f->b;
    for (int i = 0; i <= nr; ++i) { s->elo[r1 + i] = s->mlo[r1 + i]; s->ehi[r1 + i] = s->mhi[r1 + i]; }
  }
  s->have_regions = 1;
}

/* TerrainDistance._local, distance and height_under */
static void local(const cfm_solver *s, const double *p, int b, double *loc) {
  double dx = p[0] - s->bc[3 * b], dy = p[1] - s->bc[3 * b + 1], dz = p[2] - s->bc[3 * b + 2];
  loc[0] = s->bcos[b] * dx + s->bsin[b] * dy;
  loc[1] = -s->bsin[b] * dx + s->bcos[b] * dy;
  loc[2] = dz;
}

void cfm_distance(const cfm_solver *s, const double *pts, int n, double *phi, double *grad) {
  for (int p = 0; p < n; ++p) {
    const double *q = pts + 3 * p;
    double best = INFINITY, bd[3] = {0, 0, 0}, bl[3] = {0, 0, 0}, bout = 0.0;
    int bj = 0;
    for (int b = 0; b < s->nb; ++b) {
      double loc[3], dd[3], sq = 0.0, mx = -INFINITY;
      local(s, q, b, loc);
      for (int a = 0; a < 3; ++a) {
        dd[a] = fabs(loc[a]) - s->bh[3 * b + a];
        double pos = dd[a] > 0.0 ? dd[a] : 0.0;
        sq += pos * pos;
        if (dd[a] > mx) mx = dd[a];
      }
      double out = sqrt(sq), val = out + (mx < 0.0 ? mx : 0.0);
      if (val < best || b == 0) {
        best = val; bj = b; bout = out;
        for (int a = 0; a < 3; ++a) { bd[a] = dd[a]; bl[a] = loc[a]; }
      }
    }
    double gl[3];
    if (bout > 0) {
      double den = bout > 1e-12 ? bout : 1e-12;
      for (int a = 0; a < 3; ++a) gl[a] = (bd[a] > 0.0 ? bd[a] : 0.0) / den;
    } else {
      int am = 0;
      for (int a = 1; a < 3; ++a) if (bd[a] > bd[am]) am = a;
      for (int a = 0; a < 3; ++a) gl[a] = a == am ? 1.0 : 0.0;
    }
    for (int a = 0; a < 3; ++a) gl[a] = gl[a] * (bl[a] >= 0 ? 1.0 : -1.0);
    double c = s->bcos[bj], sn = s->bsin[bj];
    phi[p] = best;
    grad[3 * p] = c * gl[0] - sn * gl[1];
    grad[3 * p + 1] = sn * gl[0] + c * gl[1];
    grad[3 * p + 2] = gl[2];
  }
}

void cfm_height_under(const cfm_solver *s, const double *pts, int n, double *out) {
  for (int p = 0; p < n; ++p) {
    double top = -INFINITY, gap = INFINITY;
    int gj = 0;
    for (int b = 0; b < s->nb; ++b) {
      double loc[3], sq = 0.0;
      int over = 1;
      local(s, pts + 3 * p, b, loc);
      for (int a = 0; a < 2; ++a) {
        double dd = fabs(loc[a]) - s->bh[3 * b + a];
        if (!(dd <= 1e-9)) over = 0;
        double pos = dd > 0.0 ? dd : 0.0;
        sq += pos * pos;
      }
      if (over && s->btop[b] > top) top = s->btop[b];
      double len = sqrt(sq);
      if (len < gap || b == 0) { gap = len; gj = b; }
    }
    out[p] = isfinite(top) ? top : s->btop[gj];
  }
}
