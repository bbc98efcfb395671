#include "engine/anatomy/mesh_repair.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <deque>
#include <iomanip>
#include <limits>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include "engine/anatomy/mesh_check.h"
#include "engine/error.h"

namespace endo::anatomy {

namespace {

size_t sz(int i) { return static_cast<size_t>(i); }

std::uint64_t edge_key(int a, int b) {
  const auto lo = static_cast<std::uint64_t>(std::min(a, b));
  const auto hi = static_cast<std::uint64_t>(std::max(a, b));
  return (lo << 32) | hi;
}

struct HalfEdge {
  std::uint64_t key;
  int facet;
  int from;
  int to;
};

// Half-edges of all facets (collapsed sides skipped), sorted by undirected edge.
std::vector<HalfEdge> sorted_half_edges(const TriangleMesh& mesh) {
  std::vector<HalfEdge> h;
  h.reserve(mesh.facets.size() * 3);
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    const Facet& t = mesh.facets[f];
    for (int k = 0; k < 3; ++k) {
      const int a = t[sz(k)];
      const int b = t[sz((k + 1) % 3)];
      if (a != b) h.push_back({edge_key(a, b), static_cast<int>(f), a, b});
    }
  }
  std::sort(h.begin(), h.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return x.key != y.key ? x.key < y.key : x.facet < y.facet;
  });
  return h;
}

double bbox_diagonal(const TriangleMesh& mesh) {
  const auto b = bounds(mesh);
  return (b[1] - b[0]).norm();
}

std::string mm(const Vec3& p) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(2) << "(" << p.x() * 1e3 << ", " << p.y() * 1e3 << ", " << p.z() * 1e3
    << ") mm";
  return s.str();
}

std::string first_locations(const std::vector<Vec3>& points, size_t count = 5) {
  std::string s;
  for (size_t i = 0; i < points.size() && i < count; ++i) s += (i ? ", " : "") + mm(points[i]);
  if (points.size() > count) s += ", …";
  return s;
}

// ---------------------------------------------------------------------------
// Triangle–triangle intersection, after Möller (1997): reject by the signed
// distances of each triangle's vertices to the other's plane, then compare the
// intervals the two triangles cut on the line where the planes meet. Coplanar
// pairs go to a 2D edge-crossing / containment test.

double orient2d(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& c) {
  return (b.x() - a.x()) * (c.y() - a.y()) - (b.y() - a.y()) * (c.x() - a.x());
}

bool segments_meet_2d(const Eigen::Vector2d& p0, const Eigen::Vector2d& p1, const Eigen::Vector2d& q0,
                      const Eigen::Vector2d& q1) {
  const double d1 = orient2d(q0, q1, p0);
  const double d2 = orient2d(q0, q1, p1);
  const double d3 = orient2d(p0, p1, q0);
  const double d4 = orient2d(p0, p1, q1);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) return true;
  auto on_segment = [](const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p) {
    return std::min(a.x(), b.x()) <= p.x() && p.x() <= std::max(a.x(), b.x()) && std::min(a.y(), b.y()) <= p.y() &&
           p.y() <= std::max(a.y(), b.y());
  };
  return (d1 == 0 && on_segment(q0, q1, p0)) || (d2 == 0 && on_segment(q0, q1, p1)) ||
         (d3 == 0 && on_segment(p0, p1, q0)) || (d4 == 0 && on_segment(p0, p1, q1));
}

bool inside_2d(const std::array<Eigen::Vector2d, 3>& t, const Eigen::Vector2d& p) {
  const double a = orient2d(t[0], t[1], p);
  const double b = orient2d(t[1], t[2], p);
  const double c = orient2d(t[2], t[0], p);
  return (a >= 0 && b >= 0 && c >= 0) || (a <= 0 && b <= 0 && c <= 0);
}

bool coplanar_overlap(const std::array<Vec3, 3>& p, const std::array<Vec3, 3>& q, const Vec3& n) {
  int drop = 0;
  n.cwiseAbs().maxCoeff(&drop);
  const int u = (drop + 1) % 3;
  const int v = (drop + 2) % 3;
  std::array<Eigen::Vector2d, 3> a, b;
  for (int i = 0; i < 3; ++i) {
    a[sz(i)] = Eigen::Vector2d(p[sz(i)][u], p[sz(i)][v]);
    b[sz(i)] = Eigen::Vector2d(q[sz(i)][u], q[sz(i)][v]);
  }
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      if (segments_meet_2d(a[sz(i)], a[sz((i + 1) % 3)], b[sz(j)], b[sz((j + 1) % 3)])) return true;
    }
  }
  return inside_2d(b, a[0]) || inside_2d(a, b[0]);
}

// Signed distances of t's vertices to the plane (n, o), |n| = 1, snapped to 0 within eps.
std::array<double, 3> plane_distances(const std::array<Vec3, 3>& t, const Vec3& n, const Vec3& o, double eps) {
  std::array<double, 3> d{};
  for (int i = 0; i < 3; ++i) {
    d[sz(i)] = n.dot(t[sz(i)] - o);
    if (std::abs(d[sz(i)]) < eps) d[sz(i)] = 0.0;
  }
  return d;
}

bool same_strict_side(const std::array<double, 3>& d) {
  return (d[0] > 0 && d[1] > 0 && d[2] > 0) || (d[0] < 0 && d[1] < 0 && d[2] < 0);
}

// The segment where triangle t (distances d to the other plane) meets that plane,
// as its extreme points along `dir`.
void plane_cut(const std::array<Vec3, 3>& t, const std::array<double, 3>& d, const Vec3& dir, double& lo,
               double& hi, Vec3& lo_point, Vec3& hi_point) {
  lo = std::numeric_limits<double>::infinity();
  hi = -lo;
  auto take = [&](const Vec3& x) {
    const double s = dir.dot(x);
    if (s < lo) {
      lo = s;
      lo_point = x;
    }
    if (s > hi) {
      hi = s;
      hi_point = x;
    }
  };
  for (int i = 0; i < 3; ++i) {
    const int j = (i + 1) % 3;
    if (d[sz(i)] == 0.0) take(t[sz(i)]);
    if ((d[sz(i)] > 0 && d[sz(j)] < 0) || (d[sz(i)] < 0 && d[sz(j)] > 0)) {
      take(t[sz(i)] + (t[sz(j)] - t[sz(i)]) * (d[sz(i)] / (d[sz(i)] - d[sz(j)])));
    }
  }
}

bool triangles_intersect(const std::array<Vec3, 3>& p, const std::array<Vec3, 3>& q, Vec3& where) {
  const Vec3 np = (p[1] - p[0]).cross(p[2] - p[0]);
  const Vec3 nq = (q[1] - q[0]).cross(q[2] - q[0]);
  const double lp = np.norm();
  const double lq = nq.norm();
  if (!(lp > 0.0) || !(lq > 0.0)) return false;  // degenerate facets were removed before
  double scale = 0.0;
  for (int i = 0; i < 3; ++i) {
    scale = std::max({scale, (p[sz(i)] - p[sz((i + 1) % 3)]).norm(), (q[sz(i)] - q[sz((i + 1) % 3)]).norm()});
  }
  const double eps = 1e-12 * scale;
  const Vec3 up = np / lp;
  const Vec3 uq = nq / lq;
  const auto dp = plane_distances(p, uq, q[0], eps);
  if (same_strict_side(dp)) return false;
  const auto dq = plane_distances(q, up, p[0], eps);
  if (same_strict_side(dq)) return false;
  if (dp[0] == 0.0 && dp[1] == 0.0 && dp[2] == 0.0) {
    if (!coplanar_overlap(p, q, up)) return false;
    where = (p[0] + p[1] + p[2] + q[0] + q[1] + q[2]) / 6.0;
    return true;
  }
  Vec3 dir = up.cross(uq);
  const double dl = dir.norm();
  if (!(dl > 1e-14)) {
    // Nearly parallel planes with a vertex on the other plane: treat as coplanar.
    if (!coplanar_overlap(p, q, up)) return false;
    where = (p[0] + p[1] + p[2] + q[0] + q[1] + q[2]) / 6.0;
    return true;
  }
  dir /= dl;
  double plo, phi, qlo, qhi;
  Vec3 plo_x, phi_x, qlo_x, qhi_x;
  plane_cut(p, dp, dir, plo, phi, plo_x, phi_x);
  plane_cut(q, dq, dir, qlo, qhi, qlo_x, qhi_x);
  const double lo = std::max(plo, qlo);
  const double hi = std::min(phi, qhi);
  if (lo > hi + eps) return false;
  const double mid = 0.5 * (lo + hi);
  const double span = phi - plo;
  where = span > 0.0 ? Vec3(plo_x + (phi_x - plo_x) * ((mid - plo) / span)) : plo_x;
  return true;
}

// ---------------------------------------------------------------------------

struct LoopGeometry {
  Vec3 centroid = Vec3::Zero();
  Vec3 normal = Vec3::Zero();
  double radius = 0.0;
  double planarity = 0.0;
};

// Centroid and radius of the loop polyline weighted by length; the best-fit plane
// by principal components (Pearson 1901, "On lines and planes of closest fit":
// the normal is the least eigenvector of the points' covariance),
// signed like the vector area of the virtual cap, whose facets (b, a, centroid)
// for each boundary edge a → b continue the surface's orientation.
LoopGeometry loop_geometry(const TriangleMesh& mesh, const std::vector<int>& loop) {
  LoopGeometry g;
  const size_t n = loop.size();
  double length = 0.0;
  Vec3 weighted = Vec3::Zero();
  std::vector<double> vertex_weight(n, 0.0);
  for (size_t i = 0; i < n; ++i) {
    const Vec3& a = mesh.vertices[sz(loop[i])];
    const Vec3& b = mesh.vertices[sz(loop[(i + 1) % n])];
    const double l = (b - a).norm();
    length += l;
    weighted += l * 0.5 * (a + b);
    vertex_weight[i] += 0.5 * l;
    vertex_weight[(i + 1) % n] += 0.5 * l;
  }
  if (!(length > 0.0)) return g;
  g.centroid = weighted / length;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  Vec3 cap_area = Vec3::Zero();
  double radius_sum = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const Vec3& a = mesh.vertices[sz(loop[i])];
    const Vec3& b = mesh.vertices[sz(loop[(i + 1) % n])];
    const Vec3 d = a - g.centroid;
    cov += vertex_weight[i] * d * d.transpose();
    cap_area += (a - b).cross(g.centroid - b);
    radius_sum += (b - a).norm() * 0.5 * ((a - g.centroid).norm() + (b - g.centroid).norm());
  }
  g.radius = radius_sum / length;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Vec3 fit = eig.eigenvectors().col(0);
  if (fit.dot(cap_area) < 0.0) fit = -fit;
  g.normal = fit;
  double worst = 0.0;
  for (int v : loop) worst = std::max(worst, std::abs(fit.dot(mesh.vertices[sz(v)] - g.centroid)));
  g.planarity = g.radius > 0.0 ? worst / g.radius : std::numeric_limits<double>::infinity();
  return g;
}

// Vertex adjacency (CSR) of a mesh.
struct VertexGraph {
  std::vector<int> start;
  std::vector<int> list;
};

VertexGraph vertex_graph(const TriangleMesh& mesh) {
  const auto half = sorted_half_edges(mesh);
  std::vector<std::array<int, 2>> edges;
  for (size_t i = 0; i < half.size(); ++i) {
    if (i > 0 && half[i].key == half[i - 1].key) continue;
    edges.push_back({static_cast<int>(half[i].key >> 32), static_cast<int>(half[i].key & 0xffffffffu)});
  }
  VertexGraph g;
  g.start.assign(mesh.vertices.size() + 1, 0);
  for (const auto& e : edges) {
    ++g.start[sz(e[0]) + 1];
    ++g.start[sz(e[1]) + 1];
  }
  for (size_t v = 0; v < mesh.vertices.size(); ++v) g.start[v + 1] += g.start[v];
  g.list.resize(sz(g.start.back()));
  std::vector<int> fill(g.start.begin(), g.start.end() - 1);
  for (const auto& e : edges) {
    g.list[sz(fill[sz(e[0])]++)] = e[1];
    g.list[sz(fill[sz(e[1])]++)] = e[0];
  }
  return g;
}

// Radius of the vessel just behind a loop: the surface vertices reached from the
// loop over edges without leaving the ball of 2 × radius around the centroid, at
// least 0.2 × radius behind the loop's plane (against its outward normal); the
// median of their distances from the loop's axis. 0 when fewer than three.
double vessel_radius_behind(const TriangleMesh& mesh, const VertexGraph& graph, const std::vector<int>& loop,
                            const LoopGeometry& g) {
  const double reach = 2.0 * g.radius;
  std::vector<char> seen(mesh.vertices.size(), 0);
  std::deque<int> queue;
  for (int v : loop) {
    seen[sz(v)] = 1;
    queue.push_back(v);
  }
  std::vector<double> radial;
  while (!queue.empty()) {
    const int v = queue.front();
    queue.pop_front();
    for (int s = graph.start[sz(v)]; s < graph.start[sz(v) + 1]; ++s) {
      const int w = graph.list[sz(s)];
      if (seen[sz(w)]) continue;
      seen[sz(w)] = 1;
      const Vec3 d = mesh.vertices[sz(w)] - g.centroid;
      if (d.norm() > reach) continue;
      queue.push_back(w);
      const double depth = -d.dot(g.normal);
      if (depth >= 0.2 * g.radius) radial.push_back((d - d.dot(g.normal) * g.normal).norm());
    }
  }
  if (radial.size() < 3) return 0.0;
  const size_t mid = radial.size() / 2;
  std::nth_element(radial.begin(), radial.begin() + static_cast<std::ptrdiff_t>(mid), radial.end());
  return radial[mid];
}

// Third vertex of the facet on each boundary edge (key of the undirected edge).
std::unordered_map<std::uint64_t, int> boundary_third_vertex(const TriangleMesh& mesh) {
  std::unordered_map<std::uint64_t, int> third;
  const auto half = sorted_half_edges(mesh);
  for (size_t i = 0; i < half.size(); ++i) {
    const bool alone = (i == 0 || half[i - 1].key != half[i].key) && (i + 1 == half.size() || half[i + 1].key != half[i].key);
    if (!alone) continue;
    const Facet& t = mesh.facets[sz(half[i].facet)];
    for (int v : t) {
      if (v != half[i].from && v != half[i].to) third.emplace(half[i].key, v);
    }
  }
  return third;
}

// How the surface leaves the loop: for each boundary edge, the unit direction in
// its facet perpendicular to the edge, towards the facet's third vertex; the
// length-weighted mean of its cosine with −normal. A tube's cut end gives 1, the
// wall around a hole (continuing in the loop's plane) about 0.
double axial_departure(const TriangleMesh& mesh, const std::unordered_map<std::uint64_t, int>& third,
                       const std::vector<int>& loop, const Vec3& normal) {
  double sum = 0.0;
  double length = 0.0;
  for (size_t i = 0; i < loop.size(); ++i) {
    const int a = loop[i];
    const int b = loop[(i + 1) % loop.size()];
    const auto it = third.find(edge_key(a, b));
    if (it == third.end()) continue;
    const Vec3& pa = mesh.vertices[sz(a)];
    const Vec3& pb = mesh.vertices[sz(b)];
    const double l = (pb - pa).norm();
    if (!(l > 0.0)) continue;
    const Vec3 e = (pb - pa) / l;
    Vec3 d = mesh.vertices[sz(it->second)] - 0.5 * (pa + pb);
    d -= d.dot(e) * e;
    const double dl = d.norm();
    if (!(dl > 0.0)) continue;
    sum += l * (-normal.dot(d / dl));
    length += l;
  }
  return length > 0.0 ? sum / length : 0.0;
}

// Union–find with path halving (Tarjan 1975).
int find_root(std::vector<int>& parent, int x) {
  while (parent[sz(x)] != x) {
    parent[sz(x)] = parent[sz(parent[sz(x)])];
    x = parent[sz(x)];
  }
  return x;
}

}  // namespace

// ---------------------------------------------------------------------------

TriangleMesh weld_vertices(const TriangleMesh& mesh, double tolerance, int* merged) {
  if (!(tolerance > 0.0) || !std::isfinite(tolerance)) {
    throw InputError("weld_vertices: tolerance", std::to_string(tolerance), "a finite tolerance > 0");
  }
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    if (!mesh.vertices[v].allFinite()) {
      throw InputError("weld_vertices: vertex " + std::to_string(v), "NaN or infinite coordinates",
                       "finite coordinates");
    }
  }
  const auto box = bounds(mesh);
  const Vec3 origin = box[0];
  if ((box[1] - box[0]).maxCoeff() / tolerance > 1e15) {
    throw InputError("weld_vertices: tolerance", std::to_string(tolerance) + " for an extent of " +
                                                     std::to_string((box[1] - box[0]).maxCoeff()),
                     "a tolerance above 1e-15 × the extent");
  }
  auto cell_of = [&](const Vec3& p) {
    const Vec3 c = ((p - origin) / tolerance).array().floor();
    return std::array<std::int64_t, 3>{static_cast<std::int64_t>(c.x()), static_cast<std::int64_t>(c.y()),
                                       static_cast<std::int64_t>(c.z())};
  };
  auto hash = [](const std::array<std::int64_t, 3>& c) {
    // Teschner et al. (2003), "Optimized spatial hashing for collision detection of deformable objects".
    return static_cast<std::uint64_t>(c[0] * 73856093LL) ^ static_cast<std::uint64_t>(c[1] * 19349663LL) ^
           static_cast<std::uint64_t>(c[2] * 83492791LL);
  };
  std::unordered_map<std::uint64_t, std::vector<int>> grid;  // hash → kept vertices (new indices)
  grid.reserve(mesh.vertices.size());
  TriangleMesh out;
  std::vector<int> remap(mesh.vertices.size(), -1);
  const double tol2 = tolerance * tolerance;
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vec3& p = mesh.vertices[i];
    const auto c = cell_of(p);
    int best = -1;
    for (std::int64_t dx = -1; dx <= 1; ++dx) {
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        for (std::int64_t dz = -1; dz <= 1; ++dz) {
          const auto it = grid.find(hash({c[0] + dx, c[1] + dy, c[2] + dz}));
          if (it == grid.end()) continue;
          for (int k : it->second) {
            if ((best < 0 || k < best) && (out.vertices[sz(k)] - p).squaredNorm() <= tol2) best = k;
          }
        }
      }
    }
    if (best < 0) {
      best = static_cast<int>(out.vertices.size());
      out.vertices.push_back(p);
      grid[hash(c)].push_back(best);
    }
    remap[i] = best;
  }
  out.facets.reserve(mesh.facets.size());
  for (const Facet& t : mesh.facets) out.facets.push_back({remap[sz(t[0])], remap[sz(t[1])], remap[sz(t[2])]});
  if (merged) *merged = static_cast<int>(mesh.vertices.size() - out.vertices.size());
  return out;
}

int remove_degenerate_facets(TriangleMesh& mesh, double relative_area) {
  const double diag = bbox_diagonal(mesh);
  const double floor_area = relative_area * diag * diag;
  std::vector<Facet> kept;
  kept.reserve(mesh.facets.size());
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    const Facet& t = mesh.facets[f];
    const bool repeated = t[0] == t[1] || t[1] == t[2] || t[2] == t[0];
    if (repeated || !(facet_area(mesh, static_cast<int>(f)) >= floor_area)) continue;
    kept.push_back(t);
  }
  const int removed = static_cast<int>(mesh.facets.size() - kept.size());
  mesh.facets = std::move(kept);
  return removed;
}

int remove_duplicate_facets(TriangleMesh& mesh) {
  std::vector<std::pair<std::array<int, 3>, int>> keyed;
  keyed.reserve(mesh.facets.size());
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    std::array<int, 3> k = mesh.facets[f];
    std::sort(k.begin(), k.end());
    keyed.emplace_back(k, static_cast<int>(f));
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<char> drop(mesh.facets.size(), 0);
  for (size_t i = 1; i < keyed.size(); ++i) {
    if (keyed[i].first == keyed[i - 1].first) drop[sz(keyed[i].second)] = 1;  // a later copy
  }
  std::vector<Facet> kept;
  kept.reserve(mesh.facets.size());
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    if (!drop[f]) kept.push_back(mesh.facets[f]);
  }
  const int removed = static_cast<int>(mesh.facets.size() - kept.size());
  mesh.facets = std::move(kept);
  return removed;
}

int compact_vertices(TriangleMesh& mesh) {
  std::vector<int> remap(mesh.vertices.size(), -1);
  for (const Facet& t : mesh.facets) {
    for (int v : t) remap[sz(v)] = 0;
  }
  std::vector<Vec3> kept;
  kept.reserve(mesh.vertices.size());
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    if (remap[v] < 0) continue;
    remap[v] = static_cast<int>(kept.size());
    kept.push_back(mesh.vertices[v]);
  }
  for (Facet& t : mesh.facets) {
    for (int& v : t) v = remap[sz(v)];
  }
  const int removed = static_cast<int>(mesh.vertices.size() - kept.size());
  mesh.vertices = std::move(kept);
  return removed;
}

std::vector<Vec3> self_intersections(const TriangleMesh& mesh) {
  std::vector<Vec3> found;
  const size_t nf = mesh.facets.size();
  if (nf < 2) return found;
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    if (!mesh.vertices[v].allFinite()) {
      throw InputError("self_intersections: vertex " + std::to_string(v), "NaN or infinite coordinates",
                       "finite coordinates");
    }
  }
  std::vector<std::array<Vec3, 2>> box(nf);
  double extent_sum = 0.0;
  double extent_max = 0.0;
  for (size_t f = 0; f < nf; ++f) {
    const Facet& t = mesh.facets[f];
    Vec3 lo = mesh.vertices[sz(t[0])];
    Vec3 hi = lo;
    for (int k = 1; k < 3; ++k) {
      lo = lo.cwiseMin(mesh.vertices[sz(t[sz(k)])]);
      hi = hi.cwiseMax(mesh.vertices[sz(t[sz(k)])]);
    }
    box[f] = {lo, hi};
    extent_sum += (hi - lo).maxCoeff();
    extent_max = std::max(extent_max, (hi - lo).maxCoeff());
  }
  // Uniform grid of cell size twice the mean facet extent (at least 1/16 of the
  // largest, so that no facet spans more than 17³ cells): each facet goes into
  // the cells its bounding box overlaps; candidate pairs share a cell.
  const Vec3 origin = bounds(mesh)[0];
  const double cell = std::max({2.0 * extent_sum / static_cast<double>(nf), extent_max / 16.0,
                                1e-9 * bbox_diagonal(mesh)});
  if (!(cell > 0.0)) return found;  // every facet collapsed to one point
  auto index = [&](double x) { return static_cast<std::int64_t>(std::floor(x / cell)); };
  std::unordered_map<std::uint64_t, std::vector<int>> grid;
  std::vector<std::array<std::int64_t, 3>> cell_keys;
  for (size_t f = 0; f < nf; ++f) {
    const Vec3 lo = box[f][0] - origin;
    const Vec3 hi = box[f][1] - origin;
    for (std::int64_t i = index(lo.x()); i <= index(hi.x()); ++i) {
      for (std::int64_t j = index(lo.y()); j <= index(hi.y()); ++j) {
        for (std::int64_t k = index(lo.z()); k <= index(hi.z()); ++k) {
          // Cell key of 21 bits per axis: a wrap-around only merges distant cells,
          // which adds candidate pairs, never loses one.
          const std::uint64_t key = (static_cast<std::uint64_t>(i & 0x1fffff) << 42) |
                                    (static_cast<std::uint64_t>(j & 0x1fffff) << 21) |
                                    static_cast<std::uint64_t>(k & 0x1fffff);
          grid[key].push_back(static_cast<int>(f));
        }
      }
    }
  }
  std::vector<std::uint64_t> pairs;
  for (const auto& [key, members] : grid) {
    for (size_t a = 0; a < members.size(); ++a) {
      for (size_t b = a + 1; b < members.size(); ++b) {
        const auto f = static_cast<std::uint64_t>(std::min(members[a], members[b]));
        const auto g = static_cast<std::uint64_t>(std::max(members[a], members[b]));
        pairs.push_back((f << 32) | g);
      }
    }
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  for (std::uint64_t pair : pairs) {
    const int f = static_cast<int>(pair >> 32);
    const int g = static_cast<int>(pair & 0xffffffffu);
    const Facet& s = mesh.facets[sz(f)];
    const Facet& t = mesh.facets[sz(g)];
    bool shared = false;
    for (int a : s) {
      for (int b : t) shared = shared || a == b;
    }
    if (shared) continue;
    if ((box[sz(f)][0].array() > box[sz(g)][1].array()).any() || (box[sz(g)][0].array() > box[sz(f)][1].array()).any()) {
      continue;
    }
    const std::array<Vec3, 3> p{mesh.vertices[sz(s[0])], mesh.vertices[sz(s[1])], mesh.vertices[sz(s[2])]};
    const std::array<Vec3, 3> q{mesh.vertices[sz(t[0])], mesh.vertices[sz(t[1])], mesh.vertices[sz(t[2])]};
    Vec3 where;
    if (triangles_intersect(p, q, where)) found.push_back(where);
  }
  return found;
}

// ---------------------------------------------------------------------------

RepairedSurface diagnose_surface(TriangleMesh mesh, const RepairOptions& options, const std::string& source_name) {
  RepairReport report;
  report.input_vertices = static_cast<int>(mesh.vertices.size());
  report.input_facets = static_cast<int>(mesh.facets.size());
  if (mesh.facets.empty() || mesh.vertices.empty()) {
    throw InputError(source_name,
                     "an empty mesh (" + std::to_string(mesh.vertices.size()) + " vertices, " +
                         std::to_string(mesh.facets.size()) + " facets)",
                     "a triangle surface with at least one facet");
  }
  int non_finite = 0;
  int first_non_finite = -1;
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    if (!mesh.vertices[v].allFinite()) {
      if (first_non_finite < 0) first_non_finite = static_cast<int>(v);
      ++non_finite;
    }
  }
  if (non_finite > 0) {
    throw InputError(source_name,
                     std::to_string(non_finite) + " of " + std::to_string(mesh.vertices.size()) +
                         " vertices with NaN or infinite coordinates (first: vertex " +
                         std::to_string(first_non_finite) + ")",
                     "finite vertex coordinates");
  }
  const int nv_in = static_cast<int>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    for (int v : mesh.facets[f]) {
      if (v < 0 || v >= nv_in) {
        throw InputError(source_name + ": facet " + std::to_string(f),
                         "vertex index " + std::to_string(v) + " with " + std::to_string(nv_in) + " vertices",
                         "indices in [0, vertex count)");
      }
    }
  }
  const double diag = bbox_diagonal(mesh);
  if (!(diag > 0.0)) {
    throw InputError(source_name, "all vertices at one point (zero extent)", "a surface with a non-zero extent");
  }

  // Weld and clean (the weld tolerance and area floor are relative to the extent).
  mesh = weld_vertices(mesh, options.relative_weld_tolerance * diag, &report.welded_vertices);
  report.degenerate_removed = remove_degenerate_facets(mesh, options.relative_degenerate_area);
  report.duplicate_removed = remove_duplicate_facets(mesh);
  report.unreferenced_removed = compact_vertices(mesh);
  if (mesh.facets.empty()) {
    throw InputError(source_name,
                     "no facet left after removing " + std::to_string(report.degenerate_removed) +
                         " degenerate and " + std::to_string(report.duplicate_removed) + " duplicate facets",
                     "a triangle surface with facets of non-zero area");
  }
  // The cleaned facets as wound in the input, to count flips at the end.
  const std::vector<Facet> before_orientation = mesh.facets;

  const size_t nf = mesh.facets.size();
  const auto half = sorted_half_edges(mesh);

  // Non-manifold edges; adjacency across manifold edges with "same direction" flags.
  std::vector<std::array<int, 3>> neighbour(nf, {-1, -1, -1});
  std::vector<std::array<char, 3>> same_way(nf, {0, 0, 0});
  std::vector<int> neighbour_count(nf, 0);
  std::vector<int> corner_parent(nf * 3);
  std::iota(corner_parent.begin(), corner_parent.end(), 0);
  auto corner = [&](int f, int v) {
    const Facet& t = mesh.facets[sz(f)];
    return 3 * f + (t[0] == v ? 0 : t[1] == v ? 1 : 2);
  };
  auto unite = [&](int a, int b) {
    a = find_root(corner_parent, a);
    b = find_root(corner_parent, b);
    if (a != b) corner_parent[sz(std::max(a, b))] = std::min(a, b);
  };
  std::vector<char> on_non_manifold_edge(mesh.vertices.size(), 0);
  for (size_t i = 0; i < half.size();) {
    size_t j = i + 1;
    while (j < half.size() && half[j].key == half[i].key) ++j;
    if (j - i >= 3) {
      ++report.non_manifold_edges;
      on_non_manifold_edge[sz(half[i].from)] = 1;
      on_non_manifold_edge[sz(half[i].to)] = 1;
      report.non_manifold_locations.push_back(
          0.5 * (mesh.vertices[sz(half[i].from)] + mesh.vertices[sz(half[i].to)]));
    } else if (j - i == 2) {
      const HalfEdge& a = half[i];
      const HalfEdge& b = half[i + 1];
      const bool same = a.from == b.from;
      neighbour[sz(a.facet)][sz(neighbour_count[sz(a.facet)])] = b.facet;
      same_way[sz(a.facet)][sz(neighbour_count[sz(a.facet)]++)] = same ? 1 : 0;
      neighbour[sz(b.facet)][sz(neighbour_count[sz(b.facet)])] = a.facet;
      same_way[sz(b.facet)][sz(neighbour_count[sz(b.facet)]++)] = same ? 1 : 0;
      unite(corner(a.facet, a.from), corner(b.facet, a.from));
      unite(corner(a.facet, a.to), corner(b.facet, a.to));
    }
    i = j;
  }
  // Pinch vertices: the corners at a vertex joined across manifold edges form more
  // than one fan (the ends of non-manifold edges are not counted again).
  {
    std::vector<int> first_root(mesh.vertices.size(), -1);
    std::vector<char> pinched(mesh.vertices.size(), 0);
    for (size_t f = 0; f < nf; ++f) {
      for (int k = 0; k < 3; ++k) {
        const int v = mesh.facets[f][sz(k)];
        const int r = find_root(corner_parent, static_cast<int>(3 * f) + k);
        if (first_root[sz(v)] < 0) {
          first_root[sz(v)] = r;
        } else if (first_root[sz(v)] != r) {
          pinched[sz(v)] = 1;
        }
      }
    }
    for (size_t v = 0; v < mesh.vertices.size(); ++v) {
      if (pinched[v] && !on_non_manifold_edge[v]) {
        ++report.pinch_vertices;
        report.non_manifold_locations.push_back(mesh.vertices[v]);
      }
    }
  }

  // Consistent orientation: breadth-first from the lowest unvisited facet; each
  // neighbour's flip is fixed so that the pair traverses the shared edge in
  // opposite directions; a contradiction makes the component non-orientable.
  std::vector<int> component(nf, -1);
  std::vector<char> flip(nf, 0);
  std::vector<char> orientable;
  int components = 0;
  for (size_t seed = 0; seed < nf; ++seed) {
    if (component[seed] >= 0) continue;
    const int c = components++;
    orientable.push_back(1);
    std::deque<int> queue{static_cast<int>(seed)};
    component[seed] = c;
    while (!queue.empty()) {
      const int f = queue.front();
      queue.pop_front();
      for (int k = 0; k < neighbour_count[sz(f)]; ++k) {
        const int g = neighbour[sz(f)][sz(k)];
        const char want = static_cast<char>(flip[sz(f)] ^ same_way[sz(f)][sz(k)]);
        if (component[sz(g)] < 0) {
          component[sz(g)] = c;
          flip[sz(g)] = want;
          queue.push_back(g);
        } else if (flip[sz(g)] != want) {
          orientable[sz(c)] = 0;
        }
      }
    }
  }
  for (size_t f = 0; f < nf; ++f) {
    if (flip[f] && orientable[sz(component[f])]) std::swap(mesh.facets[f][1], mesh.facets[f][2]);
  }
  report.non_orientable_components = static_cast<int>(std::count(orientable.begin(), orientable.end(), 0));

  // Outward: the signed volume of each component with its boundary loops capped
  // by fans to their centroids (divergence theorem) must be positive.
  {
    const MeshCheck check = check_mesh(mesh);
    std::vector<int> vertex_component(mesh.vertices.size(), -1);
    for (size_t f = 0; f < nf; ++f) {
      for (int v : mesh.facets[f]) vertex_component[sz(v)] = component[f];
    }
    const auto box = bounds(mesh);
    const Vec3 o = 0.5 * (box[0] + box[1]);
    auto six_volume = [&](const Vec3& a, const Vec3& b, const Vec3& c) { return (a - o).dot((b - o).cross(c - o)); };
    std::vector<double> volume(sz(components), 0.0);
    for (size_t f = 0; f < nf; ++f) {
      const Facet& t = mesh.facets[f];
      volume[sz(component[f])] += six_volume(mesh.vertices[sz(t[0])], mesh.vertices[sz(t[1])], mesh.vertices[sz(t[2])]);
    }
    for (const auto& loop : check.boundary_loops) {
      const int c = vertex_component[sz(loop.front())];
      Vec3 centroid = Vec3::Zero();
      for (int v : loop) centroid += mesh.vertices[sz(v)];
      centroid /= static_cast<double>(loop.size());
      for (size_t i = 0; i < loop.size(); ++i) {
        const Vec3& a = mesh.vertices[sz(loop[i])];
        const Vec3& b = mesh.vertices[sz(loop[(i + 1) % loop.size()])];
        volume[sz(c)] += six_volume(b, a, centroid);  // cap facet (b, a, centroid)
      }
    }
    for (size_t f = 0; f < nf; ++f) {
      const int c = component[f];
      if (orientable[sz(c)] && volume[sz(c)] < 0.0) std::swap(mesh.facets[f][1], mesh.facets[f][2]);
    }
  }
  for (size_t f = 0; f < nf; ++f) {
    // Same cyclic order as before orientation? Otherwise the facet was flipped.
    const Facet& a = before_orientation[f];
    const Facet& b = mesh.facets[f];
    const bool same = (a == b) || (a[0] == b[1] && a[1] == b[2] && a[2] == b[0]) ||
                      (a[0] == b[2] && a[1] == b[0] && a[2] == b[1]);
    if (!same) ++report.flipped_facets;
  }

  // Boundary loops: outlets and holes.
  const MeshCheck check = check_mesh(mesh);
  report.components = check.component_count;
  report.euler_characteristic = check.euler_characteristic;
  const VertexGraph graph = vertex_graph(mesh);
  const auto third = boundary_third_vertex(mesh);
  for (const auto& loop : check.boundary_loops) {
    const LoopGeometry g = loop_geometry(mesh, loop);
    BoundaryLoop b;
    b.vertices = loop;
    b.vertex_count = static_cast<int>(loop.size());
    b.centroid = g.centroid;
    b.normal = g.normal;
    b.radius = g.radius;
    b.planarity = g.planarity;
    b.vessel_radius = g.radius > 0.0 ? vessel_radius_behind(mesh, graph, loop, g) : 0.0;
    b.axial_departure = axial_departure(mesh, third, loop, g.normal);
    const double ratio = b.vessel_radius / b.radius;
    const bool outlet = b.planarity <= options.outlet_planarity && b.vessel_radius > 0.0 &&
                        ratio <= options.outlet_radius_ratio && ratio >= 1.0 / options.outlet_radius_ratio &&
                        b.axial_departure >= options.outlet_axial_departure;
    (outlet ? report.outlets : report.holes).push_back(std::move(b));
  }

  if (options.check_self_intersections) report.self_intersection_locations = self_intersections(mesh);
  report.output_vertices = static_cast<int>(mesh.vertices.size());
  report.output_facets = static_cast<int>(mesh.facets.size());
  return {std::move(mesh), std::move(report)};
}

RepairedSurface repair_surface(TriangleMesh mesh, const RepairOptions& options, const std::string& source_name) {
  RepairedSurface r = diagnose_surface(std::move(mesh), options, source_name);
  const RepairReport& rep = r.report;
  std::vector<std::string> found;
  if (rep.non_manifold_edges > 0) {
    std::vector<Vec3> edges(rep.non_manifold_locations.begin(),
                            rep.non_manifold_locations.begin() + rep.non_manifold_edges);
    found.push_back(std::to_string(rep.non_manifold_edges) + " non-manifold edges (in three or more facets) at " +
                    first_locations(edges));
  }
  if (rep.pinch_vertices > 0) {
    std::vector<Vec3> pins(rep.non_manifold_locations.begin() + rep.non_manifold_edges,
                           rep.non_manifold_locations.end());
    found.push_back(std::to_string(rep.pinch_vertices) + " non-manifold (pinch) vertices at " + first_locations(pins));
  }
  if (rep.non_orientable_components > 0) {
    found.push_back(std::to_string(rep.non_orientable_components) + " non-orientable components");
  }
  if (!rep.holes.empty() && !options.allow_holes) {
    std::vector<Vec3> where;
    for (const Hole& h : rep.holes) where.push_back(h.centroid);
    found.push_back(std::to_string(rep.holes.size()) + " holes (boundary loops that are not vessel outlets) at " +
                    first_locations(where));
  }
  if (!rep.self_intersection_locations.empty() && !options.allow_self_intersections) {
    found.push_back(std::to_string(rep.self_intersection_locations.size()) +
                    " self-intersecting facet pairs at " + first_locations(rep.self_intersection_locations));
  }
  if (!found.empty()) {
    std::string text;
    for (size_t i = 0; i < found.size(); ++i) text += (i ? "; " : "") + found[i];
    throw InputError(source_name, text,
                     "a manifold, orientable surface without holes or self-intersections (open vessel ends are "
                     "allowed)");
  }
  return r;
}

std::string RepairReport::summary() const {
  std::ostringstream s;
  s << std::fixed << std::setprecision(2);
  s << "input " << input_vertices << " vertices, " << input_facets << " facets; output " << output_vertices
    << " vertices, " << output_facets << " facets\n";
  s << "welded " << welded_vertices << " vertices; removed " << degenerate_removed << " degenerate and "
    << duplicate_removed << " duplicate facets, " << unreferenced_removed << " unreferenced vertices\n";
  s << "flipped " << flipped_facets << " facets; " << components << " components ("
    << non_orientable_components << " non-orientable); Euler characteristic " << euler_characteristic << "\n";
  auto loops = [&](const char* name, const std::vector<BoundaryLoop>& list) {
    s << list.size() << " " << name << "\n";
    for (size_t i = 0; i < list.size(); ++i) {
      const BoundaryLoop& b = list[i];
      s << "  " << name << " " << i << ": " << b.vertex_count << " vertices, centroid " << mm(b.centroid)
        << ", radius " << b.radius * 1e3 << " mm, normal (" << std::setprecision(3) << b.normal.x() << ", "
        << b.normal.y() << ", " << b.normal.z() << "), planarity " << b.planarity << ", vessel radius behind "
        << std::setprecision(2) << b.vessel_radius * 1e3 << " mm, axial departure " << b.axial_departure << "\n";
    }
  };
  loops("outlets", outlets);
  loops("holes", holes);
  s << non_manifold_edges << " non-manifold edges, " << pinch_vertices << " pinch vertices";
  if (!non_manifold_locations.empty()) s << " at " << first_locations(non_manifold_locations);
  s << "\n" << self_intersection_locations.size() << " self-intersecting facet pairs";
  if (!self_intersection_locations.empty()) s << " at " << first_locations(self_intersection_locations);
  s << "\n";
  return s.str();
}

}  // namespace endo::anatomy
