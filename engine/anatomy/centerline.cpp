#include "engine/anatomy/centerline.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <numbers>
#include <numeric>
#include <queue>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Dense>

#include "engine/anatomy/distance_transform.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

using Index = std::int64_t;
constexpr double kInf = std::numeric_limits<double>::infinity();

std::string mm3(const Eigen::Vector3d& p) {
  std::ostringstream os;
  os.precision(6);
  os << "(" << p[0] * 1e3 << ", " << p[1] * 1e3 << ", " << p[2] * 1e3 << ") mm";
  return os.str();
}
std::string mm1(double x) {
  std::ostringstream os;
  os.precision(6);
  os << x * 1e3 << " mm";
  return os.str();
}

struct Neighbour {
  int di, dj, dk;
  double length;
};

// The voxel grid of the lumen with its distance and feature transforms.
struct Grid {
  ImageGeometry g;
  int nx = 0, ny = 0, nz = 0;
  std::size_t n = 0;
  Eigen::Matrix3d to_index = Eigen::Matrix3d::Identity();  // (direction·diag(spacing))⁻¹
  std::vector<std::uint8_t> lumen;   // the entry's 26-connected component
  std::vector<double> dist;          // D, m (0 outside the component)
  std::vector<Index> feature;        // nearest non-lumen voxel
  std::vector<Neighbour> nbr;
  double h_min = 0.0, h_max = 0.0;

  Index idx(int i, int j, int k) const {
    return static_cast<Index>(i) + static_cast<Index>(nx) * (static_cast<Index>(j) + static_cast<Index>(ny) * k);
  }
  void ijk(Index v, int& i, int& j, int& k) const {
    i = static_cast<int>(v % nx);
    j = static_cast<int>((v / nx) % ny);
    k = static_cast<int>(v / (static_cast<Index>(nx) * ny));
  }
  Eigen::Vector3d centre(Index v) const {
    int i, j, k;
    ijk(v, i, j, k);
    return g.index_to_physical(Eigen::Vector3d(i, j, k));
  }
  Eigen::Vector3d to_continuous_index(const Eigen::Vector3d& x) const { return to_index * (x - g.origin); }

  // Trilinear interpolation of the 0/1 lumen at x, border voxels replicated.
  double lumen_at(const Eigen::Vector3d& x) const {
    const Eigen::Vector3d u = to_continuous_index(x);
    std::array<int, 3> i0{};
    std::array<double, 3> f{};
    const std::array<int, 3> sz{nx, ny, nz};
    for (int a = 0; a < 3; ++a) {
      double c = std::min(std::max(u[a], 0.0), static_cast<double>(sz[a] - 1));
      int b = static_cast<int>(std::floor(c));
      if (b >= sz[a] - 1) b = std::max(0, sz[a] - 2);
      i0[a] = b;
      f[a] = sz[a] > 1 ? c - b : 0.0;
    }
    double s = 0.0;
    for (int c = 0; c < 8; ++c) {
      const int di = c & 1, dj = (c >> 1) & 1, dk = (c >> 2) & 1;
      const int i = std::min(i0[0] + di, nx - 1), j = std::min(i0[1] + dj, ny - 1), k = std::min(i0[2] + dk, nz - 1);
      const double w = (di ? f[0] : 1.0 - f[0]) * (dj ? f[1] : 1.0 - f[1]) * (dk ? f[2] : 1.0 - f[2]);
      if (lumen[static_cast<std::size_t>(idx(i, j, k))]) s += w;
    }
    return s;
  }

  // Nearest voxel of x, clamped into the image.
  Index nearest_voxel(const Eigen::Vector3d& x, std::array<int, 3>& c) const {
    const Eigen::Vector3d u = to_continuous_index(x);
    const std::array<int, 3> sz{nx, ny, nz};
    for (int a = 0; a < 3; ++a) c[a] = std::min(std::max(static_cast<int>(std::lround(u[a])), 0), sz[a] - 1);
    return idx(c[0], c[1], c[2]);
  }

  // Distance from x to the nearest non-lumen voxel centre among the features of
  // the 27 voxels around x's nearest voxel (exact at voxel centres; for other
  // points the nearest feature lies in that neighbourhood except in rare
  // configurations, where the value is a slight over-estimate). Also returns
  // the unit direction to that voxel.
  double wall_distance(const Eigen::Vector3d& x, Eigen::Vector3d* dir = nullptr) const {
    std::array<int, 3> c{};
    nearest_voxel(x, c);
    double best = kInf;
    Eigen::Vector3d bd = Eigen::Vector3d::UnitX();
    for (int dk = -1; dk <= 1; ++dk)
      for (int dj = -1; dj <= 1; ++dj)
        for (int di = -1; di <= 1; ++di) {
          const int i = c[0] + di, j = c[1] + dj, k = c[2] + dk;
          if (i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz) continue;
          const Index f = feature[static_cast<std::size_t>(idx(i, j, k))];
          if (f < 0) continue;
          const Eigen::Vector3d d = centre(f) - x;
          const double l = d.norm();
          if (l < best) {
            best = l;
            bd = l > 0.0 ? Eigen::Vector3d(d / l) : Eigen::Vector3d::UnitX();
          }
        }
    if (dir) *dir = bd;
    return best;
  }
};

std::vector<Neighbour> neighbours26(const ImageGeometry& g) {
  std::vector<Neighbour> out;
  for (int dk = -1; dk <= 1; ++dk)
    for (int dj = -1; dj <= 1; ++dj)
      for (int di = -1; di <= 1; ++di) {
        if (!di && !dj && !dk) continue;
        const double l = Eigen::Vector3d(di * g.spacing[0], dj * g.spacing[1], dk * g.spacing[2]).norm();
        out.push_back({di, dj, dk, l});
      }
  return out;
}

// Dijkstra over the lumen's 26-neighbour graph from `source`; edge cost
// length × ½(c(a) + c(b)). pred may be null.
template <class Cost>
std::vector<double> dijkstra(const Grid& G, Index source, Cost cost, std::vector<Index>* pred) {
  std::vector<double> dist(G.n, kInf);
  if (pred) pred->assign(G.n, -1);
  using Item = std::pair<double, Index>;
  std::priority_queue<Item, std::vector<Item>, std::greater<Item>> q;
  dist[static_cast<std::size_t>(source)] = 0.0;
  q.push({0.0, source});
  while (!q.empty()) {
    const auto [d, v] = q.top();
    q.pop();
    if (d > dist[static_cast<std::size_t>(v)]) continue;
    int i, j, k;
    G.ijk(v, i, j, k);
    const double cv = cost(v);
    for (const Neighbour& nb : G.nbr) {
      const int a = i + nb.di, b = j + nb.dj, c = k + nb.dk;
      if (a < 0 || b < 0 || c < 0 || a >= G.nx || b >= G.ny || c >= G.nz) continue;
      const Index w = G.idx(a, b, c);
      if (!G.lumen[static_cast<std::size_t>(w)]) continue;
      const double nd = d + nb.length * 0.5 * (cv + cost(w));
      if (nd < dist[static_cast<std::size_t>(w)]) {
        dist[static_cast<std::size_t>(w)] = nd;
        if (pred) (*pred)[static_cast<std::size_t>(w)] = v;
        q.push({nd, w});
      }
    }
  }
  return dist;
}

// A raw branch: voxel chain from its start (the parent's junction or the entry).
struct RawBranch {
  std::vector<Index> voxels;
  int parent = -1;
  int parent_point_is_start = 0;  // 1: leaves its parent at the parent's first point (entry junction)
  bool leaf = false;
};

// Gaussian smoothing of a polyline sampled at arclengths s (normalised weights).
std::vector<Eigen::Vector3d> gaussian_smooth(const std::vector<Eigen::Vector3d>& p, const std::vector<double>& s,
                                             double sigma) {
  const std::size_t n = p.size();
  std::vector<Eigen::Vector3d> out(n);
  std::size_t lo = 0;
  for (std::size_t i = 0; i < n; ++i) {
    while (lo < n && s[lo] < s[i] - 3.0 * sigma) ++lo;
    Eigen::Vector3d acc = Eigen::Vector3d::Zero();
    double wsum = 0.0;
    for (std::size_t j = lo; j < n && s[j] <= s[i] + 3.0 * sigma; ++j) {
      const double u = (s[j] - s[i]) / sigma;
      const double w = std::exp(-0.5 * u * u);
      acc += w * p[j];
      wsum += w;
    }
    out[i] = acc / wsum;
  }
  return out;
}

std::vector<double> chord_arclength(const std::vector<Eigen::Vector3d>& p) {
  std::vector<double> s(p.size(), 0.0);
  for (std::size_t i = 1; i < p.size(); ++i) s[i] = s[i - 1] + (p[i] - p[i - 1]).norm();
  return s;
}

// Resample a polyline at n+1 equally spaced arclengths (end points kept).
template <class T>
std::vector<T> resample(const std::vector<T>& v, const std::vector<double>& s, int n_seg) {
  std::vector<T> out;
  const double L = s.back();
  std::size_t j = 0;
  for (int m = 0; m <= n_seg; ++m) {
    const double t = (m == n_seg) ? L : L * m / n_seg;
    while (j + 2 < s.size() && s[j + 1] < t) ++j;
    if (s.size() == 1) {
      out.push_back(v[0]);
      continue;
    }
    const double span = s[j + 1] - s[j];
    const double a = span > 0.0 ? std::min(std::max((t - s[j]) / span, 0.0), 1.0) : 0.0;
    out.push_back((1.0 - a) * v[j] + a * v[j + 1]);
  }
  return out;
}

// Unit tangents of a polyline by central differences.
std::vector<Eigen::Vector3d> tangents(const std::vector<Eigen::Vector3d>& p) {
  const std::size_t n = p.size();
  std::vector<Eigen::Vector3d> t(n, Eigen::Vector3d::UnitZ());
  if (n < 2) return t;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d d = p[std::min(i + 1, n - 1)] - p[i == 0 ? 0 : i - 1];
    if (d.norm() > 0.0) t[i] = d.normalized();
  }
  return t;
}

// Centroid of the lumen cross-section through x normal to t (rays in the plane,
// boundary at the ½ level of the interpolated mask). Returns false if x is not
// in the lumen.
bool cross_section_centroid(const Grid& G, const Eigen::Vector3d& x, const Eigen::Vector3d& t, int rays,
                            Eigen::Vector3d& centroid) {
  if (G.lumen_at(x) < 0.5) return false;
  const double D = G.wall_distance(x);
  const double max_len = 2.0 * (std::isfinite(D) ? D : 0.0) + 2.0 * G.h_max;
  Eigen::Vector3d e1 = t.unitOrthogonal();
  Eigen::Vector3d e2 = t.cross(e1).normalized();
  const double ds = 0.5 * G.h_min;
  std::vector<double> rho(static_cast<std::size_t>(rays));
  for (int r = 0; r < rays; ++r) {
    const double th = 2.0 * std::numbers::pi * r / rays;
    const Eigen::Vector3d dir = std::cos(th) * e1 + std::sin(th) * e2;
    double a = 0.0, b = -1.0;
    for (double s = ds; s <= max_len + 1e-12 * max_len; s += ds) {
      if (G.lumen_at(x + s * dir) < 0.5) {
        b = s;
        break;
      }
      a = s;
    }
    if (b < 0.0) {
      rho[static_cast<std::size_t>(r)] = max_len;
      continue;
    }
    for (int it = 0; it < 12; ++it) {
      const double m = 0.5 * (a + b);
      (G.lumen_at(x + m * dir) < 0.5 ? b : a) = m;
    }
    rho[static_cast<std::size_t>(r)] = 0.5 * (a + b);
  }
  // Area centroid of the star polygon (fan of triangles x, b_r, b_{r+1}).
  Eigen::Vector3d acc = Eigen::Vector3d::Zero();
  double area = 0.0;
  const double sdt = std::sin(2.0 * std::numbers::pi / rays);
  for (int r = 0; r < rays; ++r) {
    const int q = (r + 1) % rays;
    const double th0 = 2.0 * std::numbers::pi * r / rays, th1 = 2.0 * std::numbers::pi * q / rays;
    const Eigen::Vector3d b0 = rho[static_cast<std::size_t>(r)] * (std::cos(th0) * e1 + std::sin(th0) * e2);
    const Eigen::Vector3d b1 = rho[static_cast<std::size_t>(q)] * (std::cos(th1) * e1 + std::sin(th1) * e2);
    const double A = 0.5 * rho[static_cast<std::size_t>(r)] * rho[static_cast<std::size_t>(q)] * sdt;
    acc += A * (b0 + b1) / 3.0;
    area += A;
  }
  centroid = area > 0.0 ? Eigen::Vector3d(x + acc / area) : x;
  return true;
}

// Local polynomial regression (Savitzky & Golay 1964; Cleveland 1979): at each
// sample, the weighted least-squares polynomial of the given degree in arclength with
// Gaussian weights of width σ; returns value and first three derivatives.
struct LocalFit {
  std::vector<Eigen::Vector3d> p, d1, d2, d3;
};
LocalFit local_polynomial_fit(const std::vector<Eigen::Vector3d>& p, const std::vector<double>& s, double sigma,
                              int degree) {
  const std::size_t n = p.size();
  LocalFit out;
  out.p.resize(n);
  out.d1.assign(n, Eigen::Vector3d::Zero());
  out.d2.assign(n, Eigen::Vector3d::Zero());
  out.d3.assign(n, Eigen::Vector3d::Zero());
  std::size_t lo = 0;
  for (std::size_t i = 0; i < n; ++i) {
    while (lo < n && s[lo] < s[i] - 3.0 * sigma) ++lo;
    std::size_t hi = lo;
    while (hi < n && s[hi] <= s[i] + 3.0 * sigma) ++hi;
    const int m = static_cast<int>(hi - lo);
    const int deg = std::min(degree, m - 1);
    if (deg <= 0) {
      out.p[i] = p[i];
      continue;
    }
    Eigen::MatrixXd A(m, deg + 1);
    Eigen::MatrixXd B(m, 3);
    for (int r = 0; r < m; ++r) {
      const std::size_t j = lo + static_cast<std::size_t>(r);
      const double u = (s[j] - s[i]) / sigma;
      const double w = std::sqrt(std::exp(-0.5 * u * u));
      double pw = 1.0;
      for (int c = 0; c <= deg; ++c) {
        A(r, c) = w * pw;
        pw *= u;
      }
      B.row(r) = w * (p[j] - p[i]).transpose();
    }
    const Eigen::MatrixXd X = A.colPivHouseholderQr().solve(B);  // coefficients in u = Δs/σ
    out.p[i] = p[i] + X.row(0).transpose();
    if (deg >= 1) out.d1[i] = X.row(1).transpose() / sigma;
    if (deg >= 2) out.d2[i] = 2.0 * X.row(2).transpose() / (sigma * sigma);
    if (deg >= 3) out.d3[i] = 6.0 * X.row(3).transpose() / (sigma * sigma * sigma);
  }
  return out;
}

Grid make_grid(const Mask& lumen, const Eigen::Vector3d& entry_point, Index& entry_voxel) {
  const ImageGeometry& g = lumen.geometry;
  const std::string where = "extract_centerline: mask";
  for (int a = 0; a < 3; ++a)
    if (g.size[a] <= 0)
      throw InputError(where, "an empty mask (size " + std::to_string(g.size[0]) + "×" + std::to_string(g.size[1]) +
                                  "×" + std::to_string(g.size[2]) + ")",
                       "at least one voxel on every axis");
  for (int a = 0; a < 3; ++a)
    if (!(g.spacing[a] > 0.0) || !std::isfinite(g.spacing[a]))
      throw InputError(where + " spacing", "spacing[" + std::to_string(a) + "] = " + std::to_string(g.spacing[a]),
                       "a finite positive spacing (m)");
  if (lumen.voxels.size() != g.voxel_count())
    throw InputError(where, std::to_string(lumen.voxels.size()) + " voxel values",
                     std::to_string(g.voxel_count()) + " (size[0]·size[1]·size[2])");
  Index count = 0;
  for (auto v : lumen.voxels) count += v != 0;
  if (count == 0) throw InputError(where, "an empty mask (no lumen voxel)", "a segmented lumen (voxels = 1)");
  if (!entry_point.allFinite()) throw InputError("extract_centerline: entry_point", "a non-finite point", "a point in the lumen");

  Grid G;
  G.g = g;
  G.nx = g.size[0];
  G.ny = g.size[1];
  G.nz = g.size[2];
  G.n = g.voxel_count();
  G.to_index = (g.direction * g.spacing.asDiagonal()).inverse();
  G.nbr = neighbours26(g);
  G.h_min = g.spacing.minCoeff();
  G.h_max = g.spacing.maxCoeff();

  // Entry voxel: the voxel nearest to the entry point must be lumen.
  const Eigen::Vector3d u = G.to_continuous_index(entry_point);
  std::array<int, 3> c{};
  bool in_image = true;
  for (int a = 0; a < 3; ++a) {
    c[a] = static_cast<int>(std::lround(u[a]));
    if (c[a] < 0 || c[a] >= g.size[a]) in_image = false;
  }
  if (!in_image || lumen.voxels[g.linear_index(c[0], c[1], c[2])] == 0) {
    double best = kInf;
    for (Index v = 0; v < static_cast<Index>(G.n); ++v)
      if (lumen.voxels[static_cast<std::size_t>(v)]) best = std::min(best, (G.centre(v) - entry_point).norm());
    throw InputError("extract_centerline: entry_point",
                     "entry point " + mm3(entry_point) + " is outside the lumen (its distance to the nearest lumen voxel centre is " +
                         mm1(best) + ")",
                     "a point whose nearest voxel is lumen");
  }
  entry_voxel = G.idx(c[0], c[1], c[2]);

  // The entry's 26-connected component.
  G.lumen.assign(G.n, 0);
  std::vector<Index> stack{entry_voxel};
  G.lumen[static_cast<std::size_t>(entry_voxel)] = 1;
  while (!stack.empty()) {
    const Index v = stack.back();
    stack.pop_back();
    int i, j, k;
    G.ijk(v, i, j, k);
    for (const Neighbour& nb : G.nbr) {
      const int a = i + nb.di, b = j + nb.dj, cc = k + nb.dk;
      if (a < 0 || b < 0 || cc < 0 || a >= G.nx || b >= G.ny || cc >= G.nz) continue;
      const Index w = G.idx(a, b, cc);
      if (lumen.voxels[static_cast<std::size_t>(w)] && !G.lumen[static_cast<std::size_t>(w)]) {
        G.lumen[static_cast<std::size_t>(w)] = 1;
        stack.push_back(w);
      }
    }
  }
  Mask comp;
  comp.geometry = g;
  comp.voxels = G.lumen;
  FeatureTransform ft = feature_transform(comp, DistanceSide::Inside);
  G.feature = std::move(ft.nearest);
  G.dist.assign(G.n, 0.0);
  for (std::size_t v = 0; v < G.n; ++v)
    if (G.lumen[v]) {
      G.dist[v] = std::sqrt(ft.squared_distance.voxels[v]);
      if (!std::isfinite(G.dist[v]))
        throw InputError(where, "a lumen that fills the whole image (no wall voxel)",
                         "a mask with non-lumen voxels around the vessel");
    }
  return G;
}

// Tree of minimal paths, cut into branches.
struct PathTree {
  std::vector<std::uint8_t> in_tree;
  std::vector<int> owner;  // first path that used the voxel (orders children)
};

std::vector<RawBranch> split_tree(const Grid& G, const std::vector<Index>& pred, const std::vector<Index>& tree_voxels,
                                  const std::vector<std::uint8_t>& in_tree, const std::vector<int>& owner, Index root) {
  // Children lists of the tree (sorted by owner, then voxel).
  std::vector<std::pair<Index, Index>> edges;  // (parent, child)
  for (Index v : tree_voxels)
    if (v != root && in_tree[static_cast<std::size_t>(v)]) edges.push_back({pred[static_cast<std::size_t>(v)], v});
  std::sort(edges.begin(), edges.end(), [&](const auto& a, const auto& b) {
    if (a.first != b.first) return a.first < b.first;
    const int oa = owner[static_cast<std::size_t>(a.second)], ob = owner[static_cast<std::size_t>(b.second)];
    if (oa != ob) return oa < ob;
    return a.second < b.second;
  });
  auto children = [&](Index v) {
    auto lo = std::lower_bound(edges.begin(), edges.end(), std::make_pair(v, std::numeric_limits<Index>::min()),
                               [](const auto& a, const auto& b) { return a.first < b.first; });
    std::vector<Index> out;
    for (auto it = lo; it != edges.end() && it->first == v; ++it) out.push_back(it->second);
    return out;
  };
  (void)G;
  std::vector<RawBranch> out;
  // Work list: (start voxel = junction or root, first voxel after it, parent branch, starts at parent's start).
  struct WorkItem {
    Index start, first;
    int parent;
    int at_start;
  };
  std::vector<WorkItem> work;
  const std::vector<Index> rc = children(root);
  for (std::size_t c = 0; c < rc.size(); ++c) work.push_back({root, rc[c], c == 0 ? -1 : 0, c == 0 ? 0 : 1});
  // Depth-first: process in order, pushing children at the front of the remaining list.
  std::size_t pos = 0;
  while (pos < work.size()) {
    const WorkItem t = work[pos++];
    RawBranch b;
    b.parent = t.parent;
    b.parent_point_is_start = t.at_start;
    b.voxels.push_back(t.start);
    Index v = t.first;
    std::vector<Index> ch;
    for (;;) {
      b.voxels.push_back(v);
      ch = children(v);
      if (ch.size() != 1) break;
      v = ch[0];
    }
    b.leaf = ch.empty();
    const int id = static_cast<int>(out.size());
    out.push_back(std::move(b));
    std::vector<WorkItem> sub;
    for (Index c : ch) sub.push_back({v, c, id, 0});
    work.insert(work.begin() + static_cast<std::ptrdiff_t>(pos), sub.begin(), sub.end());
  }
  return out;
}

double chain_length(const Grid& G, const std::vector<Index>& vox) {
  double L = 0.0;
  for (std::size_t i = 1; i < vox.size(); ++i) L += (G.centre(vox[i]) - G.centre(vox[i - 1])).norm();
  return L;
}

// Maximal inscribed radius at x. D = distance to the nearest non-lumen voxel
// centre over-estimates the distance to the true wall by the gap between the
// wall and the first voxel centre beyond it. Where the wall is met at one point
// (a flat wall) that gap is uniform in [0, h), mean h/2 — the "half-voxel bias".
// The inscribed ball of a tube meets the wall along a whole circle, crossed by
// N ≈ 2πD/h lattice columns with gaps roughly uniform in [0, h); D is the
// smallest, of mean h/(N + 1) = h²/(2πD + h). We subtract that (h = the
// geometric-mean spacing); measured on voxelised tubes it removes the +2 %
// bias at r = 2.7 h and leaves |error| < 0.5 % at r = 8 h.
double inscribed_radius(const Grid& G, const Eigen::Vector3d& x, const CenterlineParams& P) {
  const double D = G.wall_distance(x);
  if (!std::isfinite(D)) return 0.0;
  if (!P.radius_lattice_correction) return D;
  const double h = std::cbrt(G.g.spacing.prod());
  return std::max(D - h * h / (2.0 * std::numbers::pi * D + h), 0.0);
}

// Branch geometry from a voxel chain (steps 6–7 of the header).
std::vector<CenterlinePoint> branch_geometry(const Grid& G, std::vector<Eigen::Vector3d> raw, const CenterlineParams& P,
                                             double step) {
  std::vector<double> s = chord_arclength(raw);
  const double L = s.back();
  if (raw.size() < 2 || !(L > 0.0)) {
    CenterlinePoint cp;
    cp.position = raw[0];
    cp.radius = inscribed_radius(G, raw[0], P);
    return {cp};
  }
  int nseg = std::max(1, static_cast<int>(std::ceil(L / step - 1e-9)));
  std::vector<Eigen::Vector3d> pts = resample(raw, s, nseg);
  s = chord_arclength(pts);
  const double sigma0 = std::max(P.presmooth_voxels * G.h_max, 1e-300);
  std::vector<Eigen::Vector3d> smooth = gaussian_smooth(pts, s, sigma0);
  std::vector<Eigen::Vector3d> refined = pts;
  for (int it = 0; it < P.refine_iterations; ++it) {
    const std::vector<Eigen::Vector3d> t = tangents(smooth);
    for (std::size_t i = 0; i < smooth.size(); ++i) {
      Eigen::Vector3d c;
      const Eigen::Vector3d start = G.lumen_at(smooth[i]) >= 0.5 ? smooth[i] : refined[i];
      // Only the in-plane (lateral) correction is taken: the point keeps its
      // position along the tangent, so the pre-smoothing does not shorten the ends.
      if (cross_section_centroid(G, start, t[i], P.cross_section_rays, c)) {
        const Eigen::Vector3d moved = c + (pts[i] - c).dot(t[i]) * t[i];
        if (G.lumen_at(moved) >= 0.5) refined[i] = moved;
      }
    }
    s = chord_arclength(refined);
    smooth = gaussian_smooth(refined, s, sigma0);
  }
  // Final smoothing and derivatives: σ = smoothing_radii × median radius, ≥ 2 voxels.
  std::vector<double> radii;
  for (const auto& p : refined) radii.push_back(G.wall_distance(p));
  std::nth_element(radii.begin(), radii.begin() + static_cast<std::ptrdiff_t>(radii.size() / 2), radii.end());
  const double r_med = radii[radii.size() / 2];
  const double sigma = std::max(P.smoothing_radii * r_med, 2.0 * G.h_max);
  s = chord_arclength(refined);
  const LocalFit fit = local_polynomial_fit(refined, s, sigma, 4);
  // Torsion needs r''', which voxel-scale wiggles of the points spoil far more
  // than r'': a wider window (torsion_smoothing_radii) with a degree-6 fit, whose
  // bias stays small at that width.
  const double sigma_t = std::max(P.torsion_smoothing_radii * r_med, 2.0 * G.h_max);
  const LocalFit fit_t = local_polynomial_fit(refined, s, sigma_t, 6);
  std::vector<double> kappa(fit.p.size()), tau(fit.p.size());
  for (std::size_t i = 0; i < fit.p.size(); ++i) {
    // κ = |r'×r''|/|r'|³, τ = (r'×r'')·r'''/|r'×r''|² (do Carmo §1-5).
    const Eigen::Vector3d c = fit.d1[i].cross(fit.d2[i]);
    const double n1 = fit.d1[i].norm();
    const double c2 = c.squaredNorm();
    kappa[i] = n1 > 0.0 ? std::sqrt(c2) / (n1 * n1 * n1) : 0.0;
    const Eigen::Vector3d ct = fit_t.d1[i].cross(fit_t.d2[i]);
    const double ct2 = ct.squaredNorm(), nt = fit_t.d1[i].norm();
    tau[i] = ct2 > 1e-24 * std::pow(nt, 6) ? ct.dot(fit_t.d3[i]) / ct2 : 0.0;
  }
  // Resample the smoothed curve at a fixed step.
  const std::vector<double> sf = chord_arclength(fit.p);
  nseg = std::max(1, static_cast<int>(std::ceil(sf.back() / step - 1e-9)));
  const std::vector<Eigen::Vector3d> pos = resample(fit.p, sf, nseg);
  const std::vector<double> kap = resample(kappa, sf, nseg);
  const std::vector<double> tor = resample(tau, sf, nseg);
  std::vector<CenterlinePoint> out(pos.size());
  double arc = 0.0;
  for (std::size_t i = 0; i < pos.size(); ++i) {
    if (i > 0) arc += (pos[i] - pos[i - 1]).norm();
    out[i].position = pos[i];
    out[i].curvature = kap[i];
    out[i].torsion = tor[i];
    out[i].arclength = arc;
    out[i].radius = inscribed_radius(G, pos[i], P);
  }
  // The voxel lattice makes D jitter from point to point by a fraction of a
  // voxel: a local quadratic fit in arclength over σ = radius_smoothing_radii ×
  // r (exact for a linear taper, also at the ends) keeps the trend.
  if (P.radius_smoothing_radii > 0.0 && out.size() >= 3) {
    std::vector<Eigen::Vector3d> rv(out.size(), Eigen::Vector3d::Zero());
    std::vector<double> sa(out.size());
    for (std::size_t i = 0; i < out.size(); ++i) {
      rv[i][0] = out[i].radius;
      sa[i] = out[i].arclength;
    }
    const LocalFit rf = local_polynomial_fit(rv, sa, std::max(P.radius_smoothing_radii * r_med, 2.0 * G.h_max), 2);
    for (std::size_t i = 0; i < out.size(); ++i) out[i].radius = std::max(rf.p[i][0], 0.0);
  }
  return out;
}

}  // namespace

CenterlineGraph extract_centerline(const Mask& lumen, const Eigen::Vector3d& entry_point, const CenterlineParams& P) {
  Index root = -1;
  const Grid G = make_grid(lumen, entry_point, root);
  const double step = P.step > 0.0 ? P.step : 0.5 * G.h_min;

  double d_max = 0.0;
  for (std::size_t v = 0; v < G.n; ++v)
    if (G.lumen[v]) d_max = std::max(d_max, G.dist[v]);
  const double p = P.cost_power, eps = P.cost_epsilon;
  std::vector<double> cost_of(G.n, 0.0);
  for (std::size_t v = 0; v < G.n; ++v)
    if (G.lumen[v]) cost_of[v] = 1.0 / (std::pow(G.dist[v] / d_max, p) + eps);

  const std::vector<double> geo = dijkstra(G, root, [](Index) { return 1.0; }, nullptr);
  std::vector<Index> pred;
  dijkstra(G, root, [&](Index v) { return cost_of[static_cast<std::size_t>(v)]; }, &pred);

  std::vector<std::uint8_t> covered(G.n, 0), on_path(G.n, 0);
  auto stamp = [&](Index v) {
    const double R = P.invalidation_scale * G.dist[static_cast<std::size_t>(v)] + P.invalidation_voxels * G.h_min;
    int i, j, k;
    G.ijk(v, i, j, k);
    const int ri = static_cast<int>(std::ceil(R / G.g.spacing[0]));
    const int rj = static_cast<int>(std::ceil(R / G.g.spacing[1]));
    const int rk = static_cast<int>(std::ceil(R / G.g.spacing[2]));
    for (int c = std::max(0, k - rk); c <= std::min(G.nz - 1, k + rk); ++c)
      for (int b = std::max(0, j - rj); b <= std::min(G.ny - 1, j + rj); ++b)
        for (int a = std::max(0, i - ri); a <= std::min(G.nx - 1, i + ri); ++a) {
          const double dx = (a - i) * G.g.spacing[0], dy = (b - j) * G.g.spacing[1], dz = (c - k) * G.g.spacing[2];
          if (dx * dx + dy * dy + dz * dz <= R * R) covered[static_cast<std::size_t>(G.idx(a, b, c))] = 1;
        }
  };
  stamp(root);
  on_path[static_cast<std::size_t>(root)] = 1;

  struct EndPath {
    std::vector<Index> voxels;  // root … end
    bool open = false;
  };
  std::vector<EndPath> paths;
  auto take_path = [&](Index target, bool open) {
    EndPath ep;
    ep.open = open;
    for (Index v = target; v >= 0; v = pred[static_cast<std::size_t>(v)]) ep.voxels.push_back(v);
    std::reverse(ep.voxels.begin(), ep.voxels.end());
    for (Index v : ep.voxels)
      if (!on_path[static_cast<std::size_t>(v)]) {
        on_path[static_cast<std::size_t>(v)] = 1;
        stamp(v);
      }
    paths.push_back(std::move(ep));
  };

  // (a) Open ends: 26-connected groups of lumen voxels on the volume border.
  {
    std::vector<std::uint8_t> seen(G.n, 0);
    auto on_border = [&](int i, int j, int k) {
      return i == 0 || j == 0 || k == 0 || i == G.nx - 1 || j == G.ny - 1 || k == G.nz - 1;
    };
    std::vector<std::pair<double, Index>> outlets;  // (−G, target)
    for (int k = 0; k < G.nz; ++k)
      for (int j = 0; j < G.ny; ++j)
        for (int i = 0; i < G.nx; ++i) {
          if (!on_border(i, j, k)) continue;
          const Index s0 = G.idx(i, j, k);
          if (!G.lumen[static_cast<std::size_t>(s0)] || seen[static_cast<std::size_t>(s0)]) continue;
          std::vector<Index> st{s0};
          seen[static_cast<std::size_t>(s0)] = 1;
          Index best = s0;
          while (!st.empty()) {
            const Index v = st.back();
            st.pop_back();
            const double dv = G.dist[static_cast<std::size_t>(v)], db = G.dist[static_cast<std::size_t>(best)];
            if (dv > db || (dv == db && v < best)) best = v;
            int a, b, c;
            G.ijk(v, a, b, c);
            for (const Neighbour& nb : G.nbr) {
              const int x = a + nb.di, y = b + nb.dj, z = c + nb.dk;
              if (x < 0 || y < 0 || z < 0 || x >= G.nx || y >= G.ny || z >= G.nz || !on_border(x, y, z)) continue;
              const Index w = G.idx(x, y, z);
              if (G.lumen[static_cast<std::size_t>(w)] && !seen[static_cast<std::size_t>(w)]) {
                seen[static_cast<std::size_t>(w)] = 1;
                st.push_back(w);
              }
            }
          }
          outlets.push_back({-geo[static_cast<std::size_t>(best)], best});
        }
    std::sort(outlets.begin(), outlets.end());
    for (const auto& o : outlets)
      if (!covered[static_cast<std::size_t>(o.second)] && static_cast<int>(paths.size()) < P.max_endpoints)
        take_path(o.second, true);
  }
  // (b) TEASAR: the farthest (geodesic) lumen voxel not yet covered.
  {
    std::vector<Index> order;
    for (Index v = 0; v < static_cast<Index>(G.n); ++v)
      if (G.lumen[static_cast<std::size_t>(v)]) order.push_back(v);
    std::sort(order.begin(), order.end(), [&](Index a, Index b) {
      const double ga = geo[static_cast<std::size_t>(a)], gb = geo[static_cast<std::size_t>(b)];
      return ga != gb ? ga > gb : a < b;
    });
    for (Index v : order) {
      if (static_cast<int>(paths.size()) >= P.max_endpoints) break;
      if (!covered[static_cast<std::size_t>(v)]) take_path(v, false);
    }
  }

  // Tail trimming of capped-end paths; the tree is the union of kept prefixes.
  std::vector<std::uint8_t> in_tree(G.n, 0);
  std::vector<int> owner(G.n, std::numeric_limits<int>::max());
  std::vector<Index> tree_voxels;
  in_tree[static_cast<std::size_t>(root)] = 1;
  tree_voxels.push_back(root);
  for (std::size_t pi = 0; pi < paths.size(); ++pi) {
    auto& vox = paths[pi].voxels;
    std::size_t keep = vox.size();
    if (!paths[pi].open) {
      const Eigen::Vector3d last = G.centre(vox.back());
      while (keep > 1) {
        const Index v = vox[keep - 1];
        if ((G.centre(v) - last).norm() < P.tail_scale * G.dist[static_cast<std::size_t>(v)]) {
          --keep;
        } else {
          break;
        }
      }
    }
    vox.resize(keep);
    for (Index v : vox) {
      if (!in_tree[static_cast<std::size_t>(v)]) {
        in_tree[static_cast<std::size_t>(v)] = 1;
        tree_voxels.push_back(v);
      }
      owner[static_cast<std::size_t>(v)] = std::min(owner[static_cast<std::size_t>(v)], static_cast<int>(pi));
    }
  }

  // Branches, with pruning of short leaves.
  std::vector<RawBranch> raw;
  for (int round = 0;; ++round) {
    raw = split_tree(G, pred, tree_voxels, in_tree, owner, root);
    // Group leaf branches by their start voxel (junction).
    std::map<Index, std::vector<int>> at_junction;
    for (int b = 0; b < static_cast<int>(raw.size()); ++b) at_junction[raw[b].voxels.front()].push_back(b);
    bool changed = false;
    for (const auto& [junction, ids] : at_junction) {
      if (ids.size() < 2 && !(ids.size() == 1 && raw[ids[0]].parent >= 0)) continue;
      const double r_parent = G.dist[static_cast<std::size_t>(junction)];
      // Leaves too short to be vessels; if every child is such a leaf, keep the longest.
      std::vector<std::pair<double, int>> short_leaves;
      for (int b : ids) {
        const double L = chain_length(G, raw[b].voxels);
        if (raw[b].leaf && L < P.prune_radii * r_parent) short_leaves.push_back({L, b});
      }
      if (short_leaves.empty()) continue;
      std::sort(short_leaves.begin(), short_leaves.end());
      std::size_t n_prune = short_leaves.size();
      if (n_prune == ids.size()) --n_prune;  // keep the longest
      for (std::size_t q = 0; q < n_prune; ++q) {
        const auto& vox = raw[short_leaves[q].second].voxels;
        for (std::size_t i = 1; i < vox.size(); ++i) in_tree[static_cast<std::size_t>(vox[i])] = 0;
        changed = true;
      }
    }
    if (!changed) break;
    tree_voxels.erase(std::remove_if(tree_voxels.begin(), tree_voxels.end(),
                                     [&](Index v) { return !in_tree[static_cast<std::size_t>(v)]; }),
                      tree_voxels.end());
    if (round > 10000) break;
  }
  if (raw.empty())
    throw InputError("extract_centerline: lumen",
                     "no vessel end other than the entry " + mm3(entry_point) + " (the lumen is a blob around it)",
                     "a vessel lumen with at least one outlet or capped end away from the entry");

  CenterlineGraph graph;
  for (const RawBranch& rb : raw) {
    std::vector<Eigen::Vector3d> pts;
    for (Index v : rb.voxels) pts.push_back(G.centre(v));
    if (rb.parent < 0 || rb.parent_point_is_start) pts[0] = entry_point;  // branches at the entry start there
    CenterlineBranch br;
    br.points = branch_geometry(G, pts, P, step);
    br.parent = rb.parent;
    br.parent_point = -1;
    if (rb.parent >= 0)
      br.parent_point = rb.parent_point_is_start
                            ? 0
                            : static_cast<int>(graph.branches[static_cast<std::size_t>(rb.parent)].points.size()) - 1;
    if (br.parent >= 0) {
      // A child starts exactly at its parent's junction point.
      br.points[0].position =
          graph.branches[static_cast<std::size_t>(br.parent)].points[static_cast<std::size_t>(br.parent_point)].position;
      for (std::size_t i = 1; i < br.points.size(); ++i)
        br.points[i].arclength = br.points[i - 1].arclength + (br.points[i].position - br.points[i - 1].position).norm();
    }
    graph.branches.push_back(std::move(br));
  }
  return graph;
}

// ---------------------------------------------------------------------------
// Surface input.

namespace {

struct Loop {
  std::vector<int> vertices;  // in the traversal direction of their facets' edges
  Eigen::Vector3d centre, normal;  // outward normal of the cut end
  double radius = 0.0;
};

std::vector<Loop> boundary_loops(const TriangleMesh& m) {
  std::map<std::pair<int, int>, int> directed;
  for (const Facet& f : m.facets)
    for (int e = 0; e < 3; ++e) directed[{f[e], f[(e + 1) % 3]}]++;
  std::map<int, std::vector<int>> next;  // boundary edge a → b
  for (const auto& [e, c] : directed) {
    (void)c;
    if (!directed.count({e.second, e.first})) next[e.first].push_back(e.second);
  }
  std::vector<Loop> loops;
  std::map<std::pair<int, int>, bool> used;
  for (const auto& [a0, outs] : next)
    for (int b0 : outs) {
      if (used[{a0, b0}]) continue;
      Loop L;
      int a = a0, b = b0;
      for (std::size_t guard = 0; guard <= m.vertices.size() + 1; ++guard) {
        used[{a, b}] = true;
        L.vertices.push_back(a);
        if (b == a0) break;
        auto it = next.find(b);
        if (it == next.end()) break;
        int nb = -1;
        for (int c : it->second)
          if (!used[{b, c}]) {
            nb = c;
            break;
          }
        if (nb < 0) break;
        a = b;
        b = nb;
      }
      if (L.vertices.size() < 3) continue;
      Eigen::Vector3d c = Eigen::Vector3d::Zero(), area = Eigen::Vector3d::Zero();
      for (int v : L.vertices) c += m.vertices[static_cast<std::size_t>(v)];
      c /= static_cast<double>(L.vertices.size());
      for (std::size_t i = 0; i < L.vertices.size(); ++i) {
        const Eigen::Vector3d& p = m.vertices[static_cast<std::size_t>(L.vertices[i])];
        const Eigen::Vector3d& q = m.vertices[static_cast<std::size_t>(L.vertices[(i + 1) % L.vertices.size()])];
        area += 0.5 * (p - c).cross(q - c);  // Newell's area vector
      }
      L.centre = c;
      // The cap closing the loop traverses it backwards; its outward normal is −area.
      L.normal = area.norm() > 0.0 ? Eigen::Vector3d(-area.normalized()) : Eigen::Vector3d::UnitZ();
      double r = 0.0;
      for (int v : L.vertices) r += (m.vertices[static_cast<std::size_t>(v)] - c).norm();
      L.radius = r / static_cast<double>(L.vertices.size());
      loops.push_back(std::move(L));
    }
  return loops;
}

// Closes every boundary loop by a fan to its centroid, consistently oriented.
void cap_loops(TriangleMesh& m, const std::vector<Loop>& loops) {
  for (const Loop& L : loops) {
    const int c = static_cast<int>(m.vertices.size());
    m.vertices.push_back(L.centre);
    for (std::size_t i = 0; i < L.vertices.size(); ++i) {
      const int a = L.vertices[i], b = L.vertices[(i + 1) % L.vertices.size()];
      m.facets.push_back({b, a, c});
    }
  }
}

void check_mesh(const TriangleMesh& m) {
  if (m.facets.empty()) throw InputError("extract_centerline: surface", "a mesh without facets", "a lumen surface");
  for (std::size_t f = 0; f < m.facets.size(); ++f)
    for (int v : m.facets[f])
      if (v < 0 || static_cast<std::size_t>(v) >= m.vertices.size())
        throw InputError("extract_centerline: surface facet " + std::to_string(f), "vertex index " + std::to_string(v),
                         "an index below the vertex count " + std::to_string(m.vertices.size()));
  for (std::size_t v = 0; v < m.vertices.size(); ++v)
    if (!m.vertices[v].allFinite())
      throw InputError("extract_centerline: surface vertex " + std::to_string(v), "a non-finite coordinate", "finite (m)");
}

}  // namespace

Mask voxelize_surface(const TriangleMesh& surface, const ImageGeometry& geometry) {
  TriangleMesh m = surface;
  cap_loops(m, boundary_loops(m));
  Mask mask;
  mask.geometry = geometry;
  mask.voxels.assign(geometry.voxel_count(), 0);
  const int nx = geometry.size[0], ny = geometry.size[1], nz = geometry.size[2];
  if (nx <= 0 || ny <= 0 || nz <= 0) return mask;
  // Work in continuous index space: voxel centres are integer points, rays run along +i.
  const Eigen::Matrix3d to_index = (geometry.direction * geometry.spacing.asDiagonal()).inverse();
  std::vector<Eigen::Vector3d> u(m.vertices.size());
  for (std::size_t v = 0; v < u.size(); ++v) u[v] = to_index * (m.vertices[v] - geometry.origin);
  struct Hit {
    std::int64_t ray;
    double x;
    int sign;
  };
  std::vector<Hit> hits;
  // Edge function of p against edge a→b in the (j, k) plane, computed from the
  // lexicographically smaller vertex so that it is exactly antisymmetric in (a, b).
  auto edge = [&](int a, int b, double y, double z) {
    const bool swap = std::make_pair(u[a][1], u[a][2]) > std::make_pair(u[b][1], u[b][2]) ||
                      (u[a][1] == u[b][1] && u[a][2] == u[b][2] && a > b);
    const int p = swap ? b : a, q = swap ? a : b;
    const double e = (u[q][1] - u[p][1]) * (z - u[p][2]) - (u[q][2] - u[p][2]) * (y - u[p][1]);
    return swap ? -e : e;
  };
  // Top-left rule: a point on edge a→b of a counter-clockwise triangle counts iff
  // the edge direction d has d_z < 0, or d_z = 0 and d_y > 0 (antisymmetric in d).
  auto owns_edge = [&](int a, int b) {
    const double dy = u[b][1] - u[a][1], dz = u[b][2] - u[a][2];
    return dz < 0.0 || (dz == 0.0 && dy > 0.0);
  };
  for (const Facet& f : m.facets) {
    int a = f[0], b = f[1], c = f[2];
    const double A2 = (u[b][1] - u[a][1]) * (u[c][2] - u[a][2]) - (u[b][2] - u[a][2]) * (u[c][1] - u[a][1]);
    if (A2 == 0.0 || !std::isfinite(A2)) continue;
    // Outward normal's i component has the sign of A2: the +i ray leaves the lumen there.
    const int sign = A2 > 0.0 ? 1 : -1;
    if (A2 < 0.0) std::swap(b, c);
    const double ylo = std::min({u[a][1], u[b][1], u[c][1]}), yhi = std::max({u[a][1], u[b][1], u[c][1]});
    const double zlo = std::min({u[a][2], u[b][2], u[c][2]}), zhi = std::max({u[a][2], u[b][2], u[c][2]});
    const int j0 = std::max(0, static_cast<int>(std::ceil(ylo))), j1 = std::min(ny - 1, static_cast<int>(std::floor(yhi)));
    const int k0 = std::max(0, static_cast<int>(std::ceil(zlo))), k1 = std::min(nz - 1, static_cast<int>(std::floor(zhi)));
    for (int k = k0; k <= k1; ++k)
      for (int j = j0; j <= j1; ++j) {
        const double y = j, z = k;
        const double e0 = edge(b, c, y, z), e1 = edge(c, a, y, z), e2 = edge(a, b, y, z);
        auto inside = [&](double e, int p, int q) { return e > 0.0 || (e == 0.0 && owns_edge(p, q)); };
        if (!(inside(e0, b, c) && inside(e1, c, a) && inside(e2, a, b))) continue;
        const double sum = e0 + e1 + e2;
        if (!(sum > 0.0)) continue;
        const double x = (e0 * u[a][0] + e1 * u[b][0] + e2 * u[c][0]) / sum;  // barycentric λ_a = e_bc/Σ …
        hits.push_back({static_cast<std::int64_t>(j) + static_cast<std::int64_t>(ny) * k, x, sign});
      }
  }
  std::sort(hits.begin(), hits.end(), [](const Hit& p, const Hit& q) { return p.ray != q.ray ? p.ray < q.ray : p.x < q.x; });
  std::size_t h = 0;
  while (h < hits.size()) {
    const std::int64_t ray = hits[h].ray;
    std::size_t e = h;
    int total = 0;
    while (e < hits.size() && hits[e].ray == ray) total += hits[e++].sign;
    const int j = static_cast<int>(ray % ny), k = static_cast<int>(ray / ny);
    // Winding number at x = Σ signs of hits with x_hit > x.
    int w = total;
    std::size_t q = h;
    for (int i = 0; i < nx; ++i) {
      while (q < e && hits[q].x <= i) w -= hits[q++].sign;
      if (w != 0) mask.voxels[geometry.linear_index(i, j, k)] = 1;
    }
    h = e;
  }
  return mask;
}

namespace {

// The extension tube beyond an open end can hold a junction of its own (the
// medial axis of its capped far end forks, or a ragged cut leaves two end
// paths): every branch that starts beyond an open end's plane lies wholly in
// the extension and is dropped with its descendants; a parent left with one
// child is joined with it, as pruning does (step 5).
CenterlineGraph drop_branches_beyond_open_ends(CenterlineGraph graph, const std::vector<const Loop*>& extended) {
  auto starts_beyond = [&](const CenterlineBranch& b) {
    if (b.parent < 0 || b.points.empty()) return false;
    for (const Loop* L : extended) {
      const Eigen::Vector3d d = b.points.front().position - L->centre;
      const double ax = d.dot(L->normal);
      if (ax > 0.0 && (d - ax * L->normal).norm() <= 2.0 * L->radius) return true;
    }
    return false;
  };
  const std::size_t n = graph.branches.size();
  std::vector<bool> drop(n, false);
  for (std::size_t b = 0; b < n; ++b) drop[b] = starts_beyond(graph.branches[b]);
  // Branches are in depth-first order (parents first), so one pass propagates.
  for (std::size_t b = 0; b < n; ++b)
    if (graph.branches[b].parent >= 0 && drop[static_cast<std::size_t>(graph.branches[b].parent)]) drop[b] = true;
  if (std::none_of(drop.begin(), drop.end(), [](bool x) { return x; })) return graph;
  std::vector<int> remap(n, -1);
  CenterlineGraph kept;
  for (std::size_t b = 0; b < n; ++b) {
    if (drop[b]) continue;
    remap[b] = static_cast<int>(kept.branches.size());
    kept.branches.push_back(std::move(graph.branches[b]));
    if (kept.branches.back().parent >= 0)
      kept.branches.back().parent = remap[static_cast<std::size_t>(kept.branches.back().parent)];
  }
  // Join each parent that is left with exactly one child.
  for (bool joined = true; joined;) {
    joined = false;
    std::vector<int> children(kept.branches.size(), 0), only_child(kept.branches.size(), -1);
    for (std::size_t b = 0; b < kept.branches.size(); ++b)
      if (kept.branches[b].parent >= 0) {
        ++children[static_cast<std::size_t>(kept.branches[b].parent)];
        only_child[static_cast<std::size_t>(kept.branches[b].parent)] = static_cast<int>(b);
      }
    for (std::size_t p = 0; p < kept.branches.size() && !joined; ++p) {
      if (children[p] != 1) continue;
      const auto c = static_cast<std::size_t>(only_child[p]);
      CenterlineBranch& parent = kept.branches[p];
      CenterlineBranch child = std::move(kept.branches[c]);
      const int offset = static_cast<int>(parent.points.size()) - 1;  // the child starts at the parent's last point
      const double s0 = parent.points.back().arclength - child.points.front().arclength;
      for (std::size_t i = 1; i < child.points.size(); ++i) {
        CenterlinePoint q = child.points[i];
        q.arclength += s0;
        parent.points.push_back(q);
      }
      kept.branches.erase(kept.branches.begin() + static_cast<std::ptrdiff_t>(c));
      for (CenterlineBranch& b : kept.branches) {
        if (b.parent == static_cast<int>(c)) {
          b.parent = static_cast<int>(p);
          b.parent_point += offset;
        }
        if (b.parent > static_cast<int>(c)) --b.parent;
      }
      joined = true;
    }
  }
  return kept;
}

}  // namespace

CenterlineGraph extract_centerline(const TriangleMesh& surface, const Eigen::Vector3d& entry_point,
                                   const CenterlineParams& P) {
  check_mesh(surface);
  if (!entry_point.allFinite()) throw InputError("extract_centerline: entry_point", "a non-finite point", "a point in the lumen");
  const std::vector<Loop> loops = boundary_loops(surface);
  // Extend every open end except the entry's by a straight tube (see header).
  TriangleMesh m = surface;
  std::vector<const Loop*> extended;
  for (const Loop& L : loops) {
    const Eigen::Vector3d d = entry_point - L.centre;
    const double axial = d.dot(L.normal);
    const double lateral = (d - axial * L.normal).norm();
    if (std::abs(axial) < L.radius && lateral < 1.5 * L.radius) continue;  // the entry's own end
    const double len = P.extension_radii * L.radius;
    const int base = static_cast<int>(m.vertices.size());
    for (int v : L.vertices) m.vertices.push_back(m.vertices[static_cast<std::size_t>(v)] + len * L.normal);
    const std::size_t n = L.vertices.size();
    for (std::size_t i = 0; i < n; ++i) {
      const int a = L.vertices[i], b = L.vertices[(i + 1) % n];
      const int a2 = base + static_cast<int>(i), b2 = base + static_cast<int>((i + 1) % n);
      m.facets.push_back({b, a, a2});
      m.facets.push_back({b, a2, b2});
    }
    extended.push_back(&L);
  }
  // Voxel size.
  const auto bb = bounds(m);
  double h = P.voxel_size;
  if (!(h > 0.0)) {
    double r_min = kInf;
    for (const Loop& L : loops) r_min = std::min(r_min, L.radius);
    h = std::isfinite(r_min) ? r_min / 8.0 : (bb[1] - bb[0]).maxCoeff() / 100.0;
  }
  if (!(h > 0.0) || !std::isfinite(h))
    throw InputError("extract_centerline: surface", "a degenerate surface (zero extent)", "a lumen surface");
  ImageGeometry g;
  g.spacing = Eigen::Vector3d::Constant(h);
  g.origin = bb[0] - Eigen::Vector3d::Constant(2.0 * h);
  double count = 1.0;
  for (int a = 0; a < 3; ++a) {
    g.size[a] = static_cast<int>(std::ceil((bb[1][a] - bb[0][a]) / h)) + 5;
    count *= g.size[a];
  }
  if (count > static_cast<double>(P.max_voxels))
    throw InputError("extract_centerline: CenterlineParams.voxel_size",
                     "voxel size " + mm1(h) + " needs " + std::to_string(static_cast<long long>(count)) + " voxels",
                     "at most max_voxels = " + std::to_string(P.max_voxels) + " (a larger voxel_size)");
  const Mask mask = voxelize_surface(m, g);
  // An entry on its open end's plane is moved one voxel into the lumen, so its
  // voxel is lumen whatever the rounding (branch 0 then starts one voxel inside).
  Eigen::Vector3d entry = entry_point;
  for (const Loop& L : loops) {
    const Eigen::Vector3d d = entry_point - L.centre;
    const double axial = d.dot(L.normal);
    if (std::abs(axial) < L.radius && (d - axial * L.normal).norm() < 1.5 * L.radius && axial > -h)
      entry = entry_point - (axial + h) * L.normal;
  }
  CenterlineGraph graph = drop_branches_beyond_open_ends(extract_centerline(mask, entry, P), extended);
  // Cut the distal end of every leaf branch at the plane of the open end it runs into.
  std::vector<bool> has_child(graph.branches.size(), false);
  for (const auto& b : graph.branches)
    if (b.parent >= 0) has_child[static_cast<std::size_t>(b.parent)] = true;
  for (std::size_t bi = 0; bi < graph.branches.size(); ++bi) {
    if (has_child[bi]) continue;
    auto& pts = graph.branches[bi].points;
    for (const Loop* L : extended) {
      auto beyond = [&](const CenterlinePoint& q) { return (q.position - L->centre).dot(L->normal); };
      const Eigen::Vector3d d = pts.back().position - L->centre;
      const double ax = d.dot(L->normal);
      if (!(ax > 0.0) || (d - ax * L->normal).norm() > 2.0 * L->radius) continue;
      std::size_t last = pts.size() - 1;
      while (last > 0 && beyond(pts[last]) > 0.0) --last;
      if (last + 1 >= pts.size() || beyond(pts[last]) > 0.0) continue;
      const double a = beyond(pts[last]), b = beyond(pts[last + 1]);
      const double t = a / (a - b);  // a ≤ 0 < b
      CenterlinePoint cut;
      const CenterlinePoint &p0 = pts[last], &p1 = pts[last + 1];
      cut.position = p0.position + t * (p1.position - p0.position);
      cut.radius = p0.radius + t * (p1.radius - p0.radius);
      cut.curvature = p0.curvature + t * (p1.curvature - p0.curvature);
      cut.torsion = p0.torsion + t * (p1.torsion - p0.torsion);
      cut.arclength = p0.arclength + t * (p1.arclength - p0.arclength);
      pts.resize(last + 1);
      if (t > 1e-9) pts.push_back(cut);
      break;
    }
  }
  return graph;
}

}  // namespace endo::anatomy
