#include "engine/anatomy/springs.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <utility>

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

constexpr const char* kWhere = "springs";

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// 3×3 spring block k [(1 − L/ℓ) I + (L/ℓ) n nᵀ] (second derivative of
// ½ k (|d| − L)² with respect to d). At ℓ = 0 the direction is undefined; the
// linear spring's block along the rest direction is used there.
Eigen::Matrix3d spring_block(const Spring& s, const Vec3& d, const Vec3& rest_d) {
  const double len = d.norm();
  if (len <= 1e-12 * s.rest_length || len == 0.0) {
    const Vec3 n0 = rest_d.normalized();
    return s.stiffness * (n0 * n0.transpose());
  }
  const Vec3 n = d / len;
  const double r = s.rest_length / len;
  return s.stiffness * ((1.0 - r) * Eigen::Matrix3d::Identity() + r * (n * n.transpose()));
}

}  // namespace

double lloyd_tet_spring_stiffness(double tet_volume, double youngs_modulus) {
  // Lloyd, Székely & Harders 2007; VERIFICATION.md D.
  const double l = std::cbrt(12.0 * tet_volume / std::sqrt(2.0));
  return 2.0 * std::sqrt(2.0) / 25.0 * youngs_modulus * l;
}

double lloyd_triangle_spring_stiffness(double thickness, double youngs_modulus) {
  // Lloyd, Székely & Harders 2007; VERIFICATION.md D (equilateral triangle, ν = ⅓).
  return std::sqrt(3.0) / 4.0 * youngs_modulus * thickness;
}

double tet_signed_volume(const Vec3& p0, const Vec3& p1, const Vec3& p2, const Vec3& p3) {
  return (p1 - p0).cross(p2 - p0).dot(p3 - p0) / 6.0;
}

SpringNetwork springs_from_tets(const std::vector<Vec3>& points, const std::vector<Tet>& tets,
                                double youngs_modulus) {
  if (!(std::isfinite(youngs_modulus) && youngs_modulus > 0.0))
    throw InputError(std::string(kWhere) + ": youngs_modulus", num(youngs_modulus),
                     "a positive, finite value in Pa");
  const int n = static_cast<int>(points.size());
  // (edge key, k) for the six edges of every tet; sorted and merged below so
  // that the edge order is deterministic ((min, max) lexicographic).
  std::vector<std::pair<std::uint64_t, double>> entries;
  entries.reserve(tets.size() * 6);
  for (size_t t = 0; t < tets.size(); ++t) {
    const Tet& tet = tets[t];
    for (int k = 0; k < 4; ++k) {
      const int v = tet[static_cast<size_t>(k)];
      if (v < 0 || v >= n)
        throw InputError(std::string(kWhere) + ": tet " + std::to_string(t), "node index " + std::to_string(v),
                         "an index in [0, " + std::to_string(n) + ")");
      for (int m = 0; m < k; ++m)
        if (tet[static_cast<size_t>(m)] == v)
          throw InputError(std::string(kWhere) + ": tet " + std::to_string(t),
                           "node " + std::to_string(v) + " repeated", "four distinct nodes");
    }
    const double vol = std::abs(tet_signed_volume(points[static_cast<size_t>(tet[0])], points[static_cast<size_t>(tet[1])],
                                                  points[static_cast<size_t>(tet[2])], points[static_cast<size_t>(tet[3])]));
    if (!(std::isfinite(vol) && vol > 0.0))
      throw InputError(std::string(kWhere) + ": tet " + std::to_string(t), "volume " + num(vol),
                       "a positive, finite volume");
    const double k = lloyd_tet_spring_stiffness(vol, youngs_modulus);
    for (int i = 0; i < 4; ++i)
      for (int j = i + 1; j < 4; ++j) {
        const auto a = static_cast<std::uint64_t>(std::min(tet[static_cast<size_t>(i)], tet[static_cast<size_t>(j)]));
        const auto b = static_cast<std::uint64_t>(std::max(tet[static_cast<size_t>(i)], tet[static_cast<size_t>(j)]));
        entries.emplace_back((a << 32) | b, k);
      }
  }
  std::sort(entries.begin(), entries.end(),
            [](const auto& x, const auto& y) { return x.first < y.first; });

  SpringNetwork net;
  net.rest_positions = points;
  for (size_t i = 0; i < entries.size();) {
    const std::uint64_t key = entries[i].first;
    double k = 0.0;
    size_t j = i;
    for (; j < entries.size() && entries[j].first == key; ++j) k += entries[j].second;
    Spring s;
    s.a = static_cast<int>(key >> 32);
    s.b = static_cast<int>(key & 0xffffffffu);
    s.rest_length = (points[static_cast<size_t>(s.b)] - points[static_cast<size_t>(s.a)]).norm();
    s.stiffness = k;
    net.springs.push_back(s);
    i = j;
  }
  return net;
}

double spring_energy(const SpringNetwork& net, const std::vector<Vec3>& x) {
  double e = 0.0;
  for (const Spring& s : net.springs) {
    const double stretch = (x[static_cast<size_t>(s.b)] - x[static_cast<size_t>(s.a)]).norm() - s.rest_length;
    e += 0.5 * s.stiffness * stretch * stretch;
  }
  for (const Anchor& an : net.anchors) {
    const size_t v = static_cast<size_t>(an.node);
    e += 0.5 * an.stiffness * (x[v] - net.rest_positions[v]).squaredNorm();
  }
  return e;
}

void spring_forces(const SpringNetwork& net, const std::vector<Vec3>& x, std::vector<Vec3>& forces) {
  forces.resize(x.size());
  std::fill(forces.begin(), forces.end(), Vec3::Zero());
  for (const Spring& s : net.springs) {
    const Vec3 d = x[static_cast<size_t>(s.b)] - x[static_cast<size_t>(s.a)];
    const double len = d.norm();
    if (len == 0.0) continue;  // direction undefined; zero force (measure-zero case)
    // f_a = k (|d| − L) d/|d|, f_b = −f_a.
    const Vec3 f = (s.stiffness * (len - s.rest_length) / len) * d;
    forces[static_cast<size_t>(s.a)] += f;
    forces[static_cast<size_t>(s.b)] -= f;
  }
  for (const Anchor& an : net.anchors) {
    const size_t v = static_cast<size_t>(an.node);
    forces[v] -= an.stiffness * (x[v] - net.rest_positions[v]);
  }
}

TangentStiffness::TangentStiffness(const SpringNetwork& net) {
  const int n = static_cast<int>(net.rest_positions.size());
  // Node adjacency (including the node itself), CSR, sorted.
  std::vector<int> degree(static_cast<size_t>(n), 1);
  for (const Spring& s : net.springs) {
    ++degree[static_cast<size_t>(s.a)];
    ++degree[static_cast<size_t>(s.b)];
  }
  std::vector<int> start(static_cast<size_t>(n) + 1, 0);
  for (int v = 0; v < n; ++v) start[static_cast<size_t>(v) + 1] = start[static_cast<size_t>(v)] + degree[static_cast<size_t>(v)];
  std::vector<int> nbr(static_cast<size_t>(start.back()));
  std::vector<int> fill(start.begin(), start.end() - 1);
  for (int v = 0; v < n; ++v) nbr[static_cast<size_t>(fill[static_cast<size_t>(v)]++)] = v;
  for (const Spring& s : net.springs) {
    nbr[static_cast<size_t>(fill[static_cast<size_t>(s.a)]++)] = s.b;
    nbr[static_cast<size_t>(fill[static_cast<size_t>(s.b)]++)] = s.a;
  }
  // Sort and drop duplicates (parallel springs on one edge share a block).
  std::vector<int> unique_start(static_cast<size_t>(n) + 1, 0);
  {
    int w = 0;
    for (int v = 0; v < n; ++v) {
      auto b = nbr.begin() + start[static_cast<size_t>(v)];
      auto e = nbr.begin() + start[static_cast<size_t>(v) + 1];
      std::sort(b, e);
      auto last = std::unique(b, e);
      unique_start[static_cast<size_t>(v)] = w;
      for (auto it = b; it != last; ++it) nbr[static_cast<size_t>(w++)] = *it;
    }
    unique_start[static_cast<size_t>(n)] = w;
    nbr.resize(static_cast<size_t>(w));
  }

  const Eigen::Index dofs = 3 * static_cast<Eigen::Index>(n);
  matrix_.resize(dofs, dofs);
  const Eigen::Index nnz = 9 * static_cast<Eigen::Index>(nbr.size());
  matrix_.resizeNonZeros(nnz);
  int* outer = matrix_.outerIndexPtr();
  int* inner = matrix_.innerIndexPtr();
  int off = 0;
  for (int c = 0; c < n; ++c) {
    for (int j = 0; j < 3; ++j) {
      outer[3 * c + j] = off;
      for (int p = unique_start[static_cast<size_t>(c)]; p < unique_start[static_cast<size_t>(c) + 1]; ++p)
        for (int i = 0; i < 3; ++i) inner[off++] = 3 * nbr[static_cast<size_t>(p)] + i;
    }
  }
  outer[dofs] = off;
  std::fill(matrix_.valuePtr(), matrix_.valuePtr() + nnz, 0.0);

  // Offset of block (r, c): position of r in c's sorted neighbour list.
  auto block_offset = [&](int r, int c) {
    const auto b = nbr.begin() + unique_start[static_cast<size_t>(c)];
    const auto e = nbr.begin() + unique_start[static_cast<size_t>(c) + 1];
    const int p = static_cast<int>(std::lower_bound(b, e, r) - b);
    return outer[3 * c] + 3 * p;
  };
  diagonal_offsets_.resize(static_cast<size_t>(n));
  for (int v = 0; v < n; ++v) diagonal_offsets_[static_cast<size_t>(v)] = block_offset(v, v);
  spring_offsets_.resize(net.springs.size());
  for (size_t k = 0; k < net.springs.size(); ++k) {
    const Spring& s = net.springs[k];
    spring_offsets_[k] = {diagonal_offsets_[static_cast<size_t>(s.a)], block_offset(s.b, s.a), block_offset(s.a, s.b),
                          diagonal_offsets_[static_cast<size_t>(s.b)]};
  }
  assemble(net, net.rest_positions);
}

void TangentStiffness::assemble(const SpringNetwork& net, const std::vector<Vec3>& x) {
  double* val = matrix_.valuePtr();
  const int* outer = matrix_.outerIndexPtr();
  std::fill(val, val + matrix_.nonZeros(), 0.0);
  // Entry (3r+i, 3c+j) of a block at `base` in node column c.
  auto add_block = [&](int base, int c, const Eigen::Matrix3d& m, double sign) {
    const int stride = outer[3 * c + 1] - outer[3 * c];
    for (int j = 0; j < 3; ++j)
      for (int i = 0; i < 3; ++i) val[base + i + j * stride] += sign * m(i, j);
  };
  for (size_t k = 0; k < net.springs.size(); ++k) {
    const Spring& s = net.springs[k];
    const size_t a = static_cast<size_t>(s.a), b = static_cast<size_t>(s.b);
    const Eigen::Matrix3d m = spring_block(s, x[b] - x[a], net.rest_positions[b] - net.rest_positions[a]);
    const auto& o = spring_offsets_[k];
    add_block(o[0], s.a, m, 1.0);
    add_block(o[1], s.a, m, -1.0);
    add_block(o[2], s.b, m, -1.0);
    add_block(o[3], s.b, m, 1.0);
  }
  for (const Anchor& an : net.anchors) {
    const int base = diagonal_offsets_[static_cast<size_t>(an.node)];
    add_block(base, an.node, an.stiffness * Eigen::Matrix3d::Identity(), 1.0);
  }
}

Eigen::SparseMatrix<double> tangent_stiffness(const SpringNetwork& net, const std::vector<Vec3>& x) {
  TangentStiffness t(net);
  t.assemble(net, x);
  return t.matrix();
}

Eigen::Matrix<double, 6, 6> affine_strain_stiffness(const SpringNetwork& net, double cell_volume) {
  // VERIFICATION.md D: C_ijkl = Σ k |b|² n_i n_j n_k n_l / V (Cauchy–Born rule
  // for central springs; the tensor has full symmetry, so C_V(I,J) = C_ijkl).
  static constexpr int kVoigt[6][2] = {{0, 0}, {1, 1}, {2, 2}, {1, 2}, {0, 2}, {0, 1}};
  Eigen::Matrix<double, 6, 6> c = Eigen::Matrix<double, 6, 6>::Zero();
  for (const Spring& s : net.springs) {
    const Vec3 b = net.rest_positions[static_cast<size_t>(s.b)] - net.rest_positions[static_cast<size_t>(s.a)];
    const double len2 = b.squaredNorm();
    if (len2 == 0.0) continue;
    const Vec3 nvec = b / std::sqrt(len2);
    Eigen::Matrix<double, 6, 1> m;
    for (int I = 0; I < 6; ++I) m(I) = nvec(kVoigt[I][0]) * nvec(kVoigt[I][1]);
    c += (s.stiffness * len2) * (m * m.transpose());
  }
  return c / cell_volume;
}

StaticSolveResult solve_static(const SpringNetwork& net, const std::vector<Vec3>& external_forces,
                               const std::vector<FixedDof>& fixed, const StaticSolveOptions& options,
                               const std::vector<Vec3>& initial_positions) {
  const size_t n = net.rest_positions.size();
  if (!external_forces.empty() && external_forces.size() != n)
    throw InputError("solve_static: external_forces", std::to_string(external_forces.size()) + " entries",
                     "none or one per node (" + std::to_string(n) + ")");
  for (size_t v = 0; v < external_forces.size(); ++v)
    if (!external_forces[v].allFinite())
      throw InputError("solve_static: external_forces[" + std::to_string(v) + "]", "a non-finite force",
                       "finite forces in N");
  if (!initial_positions.empty() && initial_positions.size() != n)
    throw InputError("solve_static: initial_positions", std::to_string(initial_positions.size()) + " entries",
                     "none or one per node (" + std::to_string(n) + ")");
  for (size_t v = 0; v < initial_positions.size(); ++v)
    if (!initial_positions[v].allFinite())
      throw InputError("solve_static: initial_positions[" + std::to_string(v) + "]", "a non-finite position",
                       "finite positions in m");
  std::vector<char> is_fixed(3 * n, 0);
  StaticSolveResult res;
  res.positions = initial_positions.empty() ? net.rest_positions : initial_positions;
  for (size_t i = 0; i < fixed.size(); ++i) {
    const FixedDof& f = fixed[i];
    const std::string where = "solve_static: fixed[" + std::to_string(i) + "]";
    if (f.node < 0 || static_cast<size_t>(f.node) >= n)
      throw InputError(where + ".node", std::to_string(f.node), "a node index in [0, " + std::to_string(n) + ")");
    if (f.axis < 0 || f.axis > 2) throw InputError(where + ".axis", std::to_string(f.axis), "0, 1 or 2");
    if (!std::isfinite(f.displacement)) throw InputError(where + ".displacement", num(f.displacement), "a finite value in m");
    char& flag = is_fixed[3 * static_cast<size_t>(f.node) + static_cast<size_t>(f.axis)];
    if (flag) throw InputError(where, "dof (" + std::to_string(f.node) + ", " + std::to_string(f.axis) + ") fixed twice", "each dof at most once");
    flag = 1;
    res.positions[static_cast<size_t>(f.node)](f.axis) =
        net.rest_positions[static_cast<size_t>(f.node)](f.axis) + f.displacement;
  }

  const Eigen::Index dofs = 3 * static_cast<Eigen::Index>(n);
  auto potential = [&](const std::vector<Vec3>& x) {
    double p = spring_energy(net, x);
    for (size_t v = 0; v < external_forces.size(); ++v) p -= external_forces[v].dot(x[v] - net.rest_positions[v]);
    return p;
  };
  std::vector<Vec3> fint;
  Eigen::VectorXd r(dofs);
  auto residual = [&](const std::vector<Vec3>& x) {
    spring_forces(net, x, fint);
    for (size_t v = 0; v < n; ++v)
      for (int j = 0; j < 3; ++j) {
        const size_t d = 3 * v + static_cast<size_t>(j);
        r(static_cast<Eigen::Index>(d)) = is_fixed[d] ? 0.0 : fint[v](j) + (external_forces.empty() ? 0.0 : external_forces[v](j));
      }
    return r.norm();
  };

  double fext_norm = 0.0;
  for (const Vec3& f : external_forces) fext_norm += f.squaredNorm();
  fext_norm = std::sqrt(fext_norm);

  TangentStiffness tangent(net);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver;
  bool analysed = false;
  double rnorm = residual(res.positions);
  // Round-off floor of the residual: each spring force k (|d| − L) carries an
  // error of about k·ε·|x| (d = x_b − x_a loses ε·|x|), so below
  // 100 ε |x|_max √(Σ k²) the residual cannot be reduced further.
  double x_max = 0.0, k2 = 0.0;
  for (const Vec3& q : res.positions) x_max = std::max(x_max, q.cwiseAbs().maxCoeff());
  for (const Spring& s : net.springs) k2 += s.stiffness * s.stiffness;
  for (const Anchor& an : net.anchors) k2 += an.stiffness * an.stiffness;
  const double floor = 100.0 * std::numeric_limits<double>::epsilon() * x_max * std::sqrt(k2);
  const double reference = std::max(fext_norm, rnorm);
  const double target = std::max(options.relative_tolerance * reference, floor);
  std::vector<Vec3> trial(n);
  Eigen::VectorXd step(dofs);
  while (true) {
    if (rnorm <= target) {
      res.converged = true;
      break;
    }
    if (res.iterations >= options.max_iterations) break;
    tangent.assemble(net, res.positions);
    Eigen::SparseMatrix<double>& k = tangent.matrix();
    // Dirichlet rows and columns → identity scaled like the matrix.
    double diag_scale = 0.0;
    for (Eigen::Index c = 0; c < dofs; ++c) diag_scale = std::max(diag_scale, std::abs(k.coeff(c, c)));
    if (diag_scale == 0.0) diag_scale = 1.0;
    for (Eigen::Index c = 0; c < dofs; ++c)
      for (Eigen::SparseMatrix<double>::InnerIterator it(k, c); it; ++it)
        if (is_fixed[static_cast<size_t>(it.row())] || is_fixed[static_cast<size_t>(c)])
          it.valueRef() = it.row() == c ? diag_scale : 0.0;
    if (!analysed) {
      solver.analyzePattern(k);
      analysed = true;
    }
    solver.factorize(k);
    if (solver.info() != Eigen::Success) break;
    step = solver.solve(r);
    ++res.iterations;
    // Backtracking on the potential; the residual decreasing is accepted too
    // (near convergence potential differences are at round-off).
    const double p0 = potential(res.positions);
    const double slope = -r.dot(step);  // directional derivative of the potential
    double alpha = 1.0;
    double new_norm = rnorm;
    for (int h = 0; h <= options.max_line_search_halvings; ++h) {
      for (size_t v = 0; v < n; ++v)
        trial[v] = res.positions[v] + alpha * step.segment<3>(3 * static_cast<Eigen::Index>(v));
      const double p1 = potential(trial);
      new_norm = residual(trial);
      if (p1 <= p0 + 1e-4 * alpha * std::min(slope, 0.0) || new_norm < rnorm) break;
      alpha *= 0.5;
    }
    res.positions.swap(trial);
    rnorm = new_norm;  // r now holds the residual at the new positions
  }
  res.residual_norm = rnorm;
  // Reactions: minus the unbalanced force at the fixed dofs.
  spring_forces(net, res.positions, fint);
  res.reactions.assign(n, Vec3::Zero());
  for (size_t v = 0; v < n; ++v)
    for (int j = 0; j < 3; ++j)
      if (is_fixed[3 * v + static_cast<size_t>(j)])
        res.reactions[v](j) = -(fint[v](j) + (external_forces.empty() ? 0.0 : external_forces[v](j)));
  return res;
}

}  // namespace endo::anatomy
