#include "engine/anatomy/surface_ops.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <iterator>
#include <queue>
#include <string>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

std::uint64_t edge_key(int a, int b) {
  const auto lo = static_cast<std::uint64_t>(std::min(a, b));
  const auto hi = static_cast<std::uint64_t>(std::max(a, b));
  return (lo << 32) | hi;
}

void validate_facets(const TriangleMesh& mesh, const char* where) {
  const int nv = static_cast<int>(mesh.vertices.size());
  for (size_t f = 0; f < mesh.facets.size(); ++f) {
    for (int v : mesh.facets[f]) {
      if (v < 0 || v >= nv) {
        throw InputError(std::string(where) + ": mesh.facets[" + std::to_string(f) + "]",
                         "vertex index " + std::to_string(v) + " with " + std::to_string(nv) + " vertices",
                         "indices in [0, vertex count)");
      }
    }
  }
}

// Undirected edges with the number of facets on each.
struct EdgeUse {
  std::uint64_t key;
  int count;
};

std::vector<EdgeUse> edge_uses(const TriangleMesh& mesh) {
  std::vector<std::uint64_t> keys;
  keys.reserve(mesh.facets.size() * 3);
  for (const Facet& t : mesh.facets) {
    for (size_t k = 0; k < 3; ++k) {
      const int a = t[k];
      const int b = t[(k + 1) % 3];
      if (a != b) keys.push_back(edge_key(a, b));
    }
  }
  std::sort(keys.begin(), keys.end());
  std::vector<EdgeUse> out;
  for (size_t i = 0; i < keys.size();) {
    size_t j = i + 1;
    while (j < keys.size() && keys[j] == keys[i]) ++j;
    out.push_back({keys[i], static_cast<int>(j - i)});
    i = j;
  }
  return out;
}

// Vertices that must not move: on a boundary or non-manifold edge, or in a facet
// with a repeated vertex.
std::vector<char> locked_vertices(const TriangleMesh& mesh, const std::vector<EdgeUse>& edges) {
  std::vector<char> locked(mesh.vertices.size(), 0);
  for (const EdgeUse& e : edges) {
    if (e.count == 2) continue;
    locked[static_cast<size_t>(e.key >> 32)] = 1;
    locked[static_cast<size_t>(e.key & 0xffffffffu)] = 1;
  }
  for (const Facet& t : mesh.facets) {
    if (t[0] == t[1] || t[1] == t[2] || t[2] == t[0]) {
      for (int v : t) locked[static_cast<size_t>(v)] = 1;
    }
  }
  return locked;
}

// Vertex neighbours in compressed rows.
struct Neighbours {
  std::vector<int> start;
  std::vector<int> index;
};

Neighbours neighbours(size_t vertex_count, const std::vector<EdgeUse>& edges) {
  Neighbours n;
  n.start.assign(vertex_count + 1, 0);
  for (const EdgeUse& e : edges) {
    ++n.start[static_cast<size_t>(e.key >> 32) + 1];
    ++n.start[static_cast<size_t>(e.key & 0xffffffffu) + 1];
  }
  for (size_t v = 0; v < vertex_count; ++v) n.start[v + 1] += n.start[v];
  n.index.resize(static_cast<size_t>(n.start.back()));
  std::vector<int> fill(n.start.begin(), n.start.end() - 1);
  for (const EdgeUse& e : edges) {
    const int a = static_cast<int>(e.key >> 32);
    const int b = static_cast<int>(e.key & 0xffffffffu);
    n.index[static_cast<size_t>(fill[static_cast<size_t>(a)]++)] = b;
    n.index[static_cast<size_t>(fill[static_cast<size_t>(b)]++)] = a;
  }
  return n;
}

// Fixed-weight umbrella smoothing: `factors` are applied in turn, one pass each
// (Taubin 1995: x' = x + f·Δx, Δx_i = mean_{j ∈ N(i)} x_j − x_i).
void umbrella_passes(TriangleMesh& mesh, const std::vector<double>& factors) {
  if (mesh.facets.empty() || factors.empty()) return;
  const std::vector<EdgeUse> edges = edge_uses(mesh);
  const std::vector<char> locked = locked_vertices(mesh, edges);
  const Neighbours nb = neighbours(mesh.vertices.size(), edges);
  std::vector<Vec3> next(mesh.vertices.size());
  for (const double f : factors) {
    for (size_t v = 0; v < mesh.vertices.size(); ++v) {
      const int begin = nb.start[v];
      const int end = nb.start[v + 1];
      if (locked[v] || begin == end) {
        next[v] = mesh.vertices[v];
        continue;
      }
      Vec3 mean = Vec3::Zero();
      for (int s = begin; s < end; ++s) mean += mesh.vertices[static_cast<size_t>(nb.index[static_cast<size_t>(s)])];
      mean /= static_cast<double>(end - begin);
      next[v] = mesh.vertices[v] + f * (mean - mesh.vertices[v]);
    }
    mesh.vertices.swap(next);
  }
}

// Error quadric Q = [A b; bᵀ c] of Garland & Heckbert 1997: Δ(v) = vᵀAv + 2bᵀv + c,
// the sum of squared distances of v to a set of planes.
struct Quadric {
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Vec3 b = Vec3::Zero();
  double c = 0.0;

  void add_plane(const Vec3& n, double d, double w) {
    a.noalias() += w * n * n.transpose();
    b += w * d * n;
    c += w * d * d;
  }
  Quadric& operator+=(const Quadric& o) {
    a += o.a;
    b += o.b;
    c += o.c;
    return *this;
  }
  double error(const Vec3& v) const { return std::max(0.0, v.dot(a * v) + 2.0 * b.dot(v) + c); }
};

// Position minimising Q, found about the edge midpoint m with a truncated
// eigen-decomposition (pseudo-inverse) of A (Lindstrom 2000, "Out-of-core
// simplification of large polygonal models"): directions in which the quadric is
// flat (eigenvalue < 1e-3 of the largest — a planar or cylindrical neighbourhood)
// keep the midpoint's coordinate instead of running off along the surface.
Vec3 optimal_position(const Quadric& q, const Vec3& p0, const Vec3& p1) {
  const Vec3 m = 0.5 * (p0 + p1);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
  eig.computeDirect(q.a);
  const Vec3& lambda = eig.eigenvalues();  // ascending
  const double lmax = lambda[2];
  if (!(lmax > 0.0)) return m;
  const Vec3 residual = -q.b - q.a * m;  // A (v − m) = −b − A m
  Vec3 v = m;
  for (int k = 0; k < 3; ++k) {
    if (lambda[k] > 1e-3 * lmax) {
      const Vec3 u = eig.eigenvectors().col(k);
      v += u * (u.dot(residual) / lambda[k]);
    }
  }
  return v;
}

struct Candidate {
  double cost;
  int a;
  int b;
  unsigned version_a;
  unsigned version_b;
  Vec3 position;
};

struct CostGreater {
  bool operator()(const Candidate& x, const Candidate& y) const { return x.cost > y.cost; }
};

}  // namespace

void taubin_smooth(TriangleMesh& mesh, int iterations, double lambda, double mu) {
  if (iterations < 0) {
    throw InputError("taubin_smooth: iterations", std::to_string(iterations), "iterations >= 0");
  }
  if (!(lambda > 0.0) || !(mu < -lambda) || !std::isfinite(mu)) {
    throw InputError("taubin_smooth: lambda, mu", "lambda " + std::to_string(lambda) + ", mu " + std::to_string(mu),
                     "0 < lambda < -mu (Taubin 1995)");
  }
  validate_facets(mesh, "taubin_smooth");
  std::vector<double> factors;
  factors.reserve(static_cast<size_t>(2 * iterations));
  for (int i = 0; i < iterations; ++i) {
    factors.push_back(lambda);
    factors.push_back(mu);
  }
  umbrella_passes(mesh, factors);
}

void laplacian_smooth(TriangleMesh& mesh, int iterations, double lambda) {
  if (iterations < 0) {
    throw InputError("laplacian_smooth: iterations", std::to_string(iterations), "iterations >= 0");
  }
  if (!(lambda > 0.0 && lambda <= 1.0)) {
    throw InputError("laplacian_smooth: lambda", std::to_string(lambda), "0 < lambda <= 1");
  }
  validate_facets(mesh, "laplacian_smooth");
  umbrella_passes(mesh, std::vector<double>(static_cast<size_t>(iterations), lambda));
}

void decimate(TriangleMesh& mesh, int target_facets) {
  if (target_facets < 0) {
    throw InputError("decimate: target_facets", std::to_string(target_facets), "target_facets >= 0");
  }
  validate_facets(mesh, "decimate");
  const size_t nv = mesh.vertices.size();
  const size_t nf = mesh.facets.size();
  std::vector<Vec3>& pos = mesh.vertices;
  std::vector<Facet>& facets = mesh.facets;

  const std::vector<EdgeUse> edges = edge_uses(mesh);
  const std::vector<char> locked = locked_vertices(mesh, edges);
  std::vector<std::vector<int>> vertex_facets(nv);
  for (size_t f = 0; f < nf; ++f) {
    for (size_t k = 0; k < 3; ++k) {
      const int v = facets[f][k];
      auto& list = vertex_facets[static_cast<size_t>(v)];
      if (list.empty() || list.back() != static_cast<int>(f)) list.push_back(static_cast<int>(f));
    }
  }

  // Degenerate-facet floor relative to the mesh's scale (as in check_mesh, with a
  // margin): 2·area ≥ 1e-10·(bbox diagonal)².
  const auto box = bounds(mesh);
  const double cross_floor = 1e-10 * (box[1] - box[0]).squaredNorm();

  // Fundamental quadrics K_p = p pᵀ of each facet plane p (Garland & Heckbert
  // 1997), summed at the facet's vertices; weighted by the facet's area (a common
  // variant) so that the slivers of a marching-cubes surface carry little weight.
  std::vector<Quadric> quadric(nv);
  for (size_t f = 0; f < nf; ++f) {
    const Facet& t = facets[f];
    const Vec3 cross = (pos[static_cast<size_t>(t[1])] - pos[static_cast<size_t>(t[0])])
                           .cross(pos[static_cast<size_t>(t[2])] - pos[static_cast<size_t>(t[0])]);
    const double len = cross.norm();
    if (!(len > 0.0)) continue;
    const Vec3 n = cross / len;
    const double d = -n.dot(pos[static_cast<size_t>(t[0])]);
    for (int v : t) quadric[static_cast<size_t>(v)].add_plane(n, d, 0.5 * len);
  }

  std::vector<char> vertex_alive(nv, 1);
  std::vector<char> facet_alive(nf, 1);
  std::vector<unsigned> version(nv, 0);
  std::priority_queue<Candidate, std::vector<Candidate>, CostGreater> heap;
  auto push = [&](int a, int b) {
    if (locked[static_cast<size_t>(a)] || locked[static_cast<size_t>(b)]) return;
    Quadric q = quadric[static_cast<size_t>(a)];
    q += quadric[static_cast<size_t>(b)];
    const Vec3 v = optimal_position(q, pos[static_cast<size_t>(a)], pos[static_cast<size_t>(b)]);
    heap.push({q.error(v), a, b, version[static_cast<size_t>(a)], version[static_cast<size_t>(b)], v});
  };
  for (const EdgeUse& e : edges) push(static_cast<int>(e.key >> 32), static_cast<int>(e.key & 0xffffffffu));

  auto has = [&](int f, int v) {
    const Facet& t = facets[static_cast<size_t>(f)];
    return t[0] == v || t[1] == v || t[2] == v;
  };
  auto third = [&](int f, int a, int b) {
    for (int v : facets[static_cast<size_t>(f)]) {
      if (v != a && v != b) return v;
    }
    return -1;
  };
  std::vector<int> na, nb, common;
  auto collect_neighbours = [&](int v, std::vector<int>& out) {
    out.clear();
    for (int f : vertex_facets[static_cast<size_t>(v)]) {
      for (int w : facets[static_cast<size_t>(f)]) {
        if (w != v) out.push_back(w);
      }
    }
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
  };
  // Is there a live facet at v containing both x and y?
  auto facet_with = [&](int v, int x, int y) {
    for (int f : vertex_facets[static_cast<size_t>(v)]) {
      if (has(f, x) && has(f, y)) return true;
    }
    return false;
  };

  long long live = static_cast<long long>(nf);
  std::vector<int> shared;
  while (live > target_facets && live > 4 && !heap.empty()) {
    const Candidate cand = heap.top();
    heap.pop();
    const int a = cand.a;
    const int b = cand.b;
    if (!vertex_alive[static_cast<size_t>(a)] || !vertex_alive[static_cast<size_t>(b)] ||
        cand.version_a != version[static_cast<size_t>(a)] || cand.version_b != version[static_cast<size_t>(b)]) {
      continue;  // stale entry
    }
    // The two facets on edge ab (a manifold interior edge: locked vertices aside,
    // every edge has exactly two).
    shared.clear();
    for (int f : vertex_facets[static_cast<size_t>(a)]) {
      if (has(f, b)) shared.push_back(f);
    }
    if (shared.size() != 2) continue;
    const int c = third(shared[0], a, b);
    const int d = third(shared[1], a, b);
    if (c < 0 || d < 0 || c == d) continue;

    // Link condition (Dey, Edelsbrunner, Guha & Nekhayev 1999): Lk(a) ∩ Lk(b) = Lk(ab) = {c, d}.
    collect_neighbours(a, na);
    collect_neighbours(b, nb);
    common.clear();
    std::set_intersection(na.begin(), na.end(), nb.begin(), nb.end(), std::back_inserter(common));
    if (common.size() != 2) continue;  // {c, d} plus another shared neighbour
    if (facet_with(a, c, d) && facet_with(b, c, d)) continue;  // edge cd in both links

    // Geometry: no facet around a or b may flip (normal turning by more than
    // ~78°, cos < 0.2) or become degenerate.
    const Vec3& target = cand.position;
    bool ok = true;
    for (int end = 0; end < 2 && ok; ++end) {
      const int moved = end == 0 ? a : b;
      for (int f : vertex_facets[static_cast<size_t>(moved)]) {
        if (f == shared[0] || f == shared[1]) continue;
        const Facet& t = facets[static_cast<size_t>(f)];
        std::array<Vec3, 3> p_old, p_new;
        for (size_t k = 0; k < 3; ++k) {
          p_old[k] = pos[static_cast<size_t>(t[k])];
          p_new[k] = (t[k] == a || t[k] == b) ? target : p_old[k];
        }
        const Vec3 n_old = (p_old[1] - p_old[0]).cross(p_old[2] - p_old[0]);
        const Vec3 n_new = (p_new[1] - p_new[0]).cross(p_new[2] - p_new[0]);
        const double len_new = n_new.norm();
        const double len_old = n_old.norm();
        if (len_new < cross_floor && len_new < len_old) {
          ok = false;
          break;
        }
        if (len_old > 0.0 && n_new.dot(n_old) < 0.2 * len_new * len_old) {
          ok = false;
          break;
        }
      }
    }
    if (!ok) continue;

    // Collapse b into a.
    for (int f : vertex_facets[static_cast<size_t>(b)]) {
      if (f == shared[0] || f == shared[1]) continue;
      for (int& v : facets[static_cast<size_t>(f)]) {
        if (v == b) v = a;
      }
      vertex_facets[static_cast<size_t>(a)].push_back(f);
    }
    for (int f : shared) {
      facet_alive[static_cast<size_t>(f)] = 0;
      for (int v : {a, c, d}) {
        auto& list = vertex_facets[static_cast<size_t>(v)];
        list.erase(std::remove(list.begin(), list.end(), f), list.end());
      }
    }
    vertex_facets[static_cast<size_t>(b)].clear();
    vertex_alive[static_cast<size_t>(b)] = 0;
    pos[static_cast<size_t>(a)] = target;
    quadric[static_cast<size_t>(a)] += quadric[static_cast<size_t>(b)];
    ++version[static_cast<size_t>(a)];
    live -= 2;
    collect_neighbours(a, na);
    for (int n : na) push(a, n);
  }

  // Compact: live facets, referenced vertices only, indices renumbered in order.
  std::vector<int> remap(nv, -1);
  std::vector<Vec3> kept_vertices;
  std::vector<Facet> kept_facets;
  kept_facets.reserve(static_cast<size_t>(live));
  for (size_t f = 0; f < nf; ++f) {
    if (!facet_alive[f]) continue;
    Facet t = facets[f];
    for (int& v : t) {
      int& r = remap[static_cast<size_t>(v)];
      if (r < 0) {
        r = static_cast<int>(kept_vertices.size());
        kept_vertices.push_back(pos[static_cast<size_t>(v)]);
      }
      v = r;
    }
    kept_facets.push_back(t);
  }
  mesh.vertices = std::move(kept_vertices);
  mesh.facets = std::move(kept_facets);
}

}  // namespace endo::anatomy
