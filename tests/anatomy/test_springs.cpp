// Spring networks from linear FEM (Lloyd, Székely & Harders 2007):
// VERIFICATION.md D's exact lattice numbers, energy/force/tangent consistency,
// and static solves with known answers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <random>

#include <Eigen/Dense>

#include "engine/anatomy/springs.h"
#include "engine/error.h"

namespace endo::anatomy {
namespace {

// Node (i, j, k) of an (n+1)³ grid of unit spacing.
int grid_node(int n, int i, int j, int k) { return i + (n + 1) * (j + (n + 1) * k); }

// n³ unit cubes, each split into the 6 Kuhn tets (vertices 0, e_a, e_a+e_b,
// (1,1,1) over the 6 axis orders), positively oriented.
void kuhn_block(int n, std::vector<Vec3>& points, std::vector<Tet>& tets) {
  points.clear();
  tets.clear();
  for (int k = 0; k <= n; ++k)
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) points.emplace_back(i, j, k);
  static constexpr int kOrders[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        for (const auto& order : kOrders) {
          std::array<int, 3> c{i, j, k};
          Tet t;
          t[0] = grid_node(n, c[0], c[1], c[2]);
          for (int s = 0; s < 2; ++s) {
            ++c[static_cast<size_t>(order[s])];
            t[static_cast<size_t>(s) + 1] = grid_node(n, c[0], c[1], c[2]);
          }
          t[3] = grid_node(n, i + 1, j + 1, k + 1);
          if (tet_signed_volume(points[static_cast<size_t>(t[0])], points[static_cast<size_t>(t[1])],
                                points[static_cast<size_t>(t[2])], points[static_cast<size_t>(t[3])]) < 0)
            std::swap(t[2], t[3]);
          tets.push_back(t);
        }
}

// Compliance-derived moduli of a Voigt stiffness (engineering shear strains).
double uniaxial_modulus(const Eigen::Matrix<double, 6, 6>& c, const Vec3& dir) {
  const Vec3 n = dir.normalized();
  Eigen::Matrix<double, 6, 1> s;  // Voigt stress of σ = n nᵀ; also the strain-projection vector
  s << n.x() * n.x(), n.y() * n.y(), n.z() * n.z(), n.y() * n.z(), n.x() * n.z(), n.x() * n.y();
  const Eigen::Matrix<double, 6, 6> compliance = c.inverse();
  return 1.0 / s.dot(compliance * s);
}

TEST(Springs, LloydFormulas) {
  // Regular tet of edge l has V = l³/(6√2): the formula must return (2√2/25) E l.
  for (double l : {1e-4, 0.37, 2.0}) {
    const double v = l * l * l / (6.0 * std::sqrt(2.0));
    EXPECT_NEAR(lloyd_tet_spring_stiffness(v, 3.5e5), 2.0 * std::sqrt(2.0) / 25.0 * 3.5e5 * l, 1e-9 * 3.5e5 * l);
  }
  EXPECT_DOUBLE_EQ(lloyd_triangle_spring_stiffness(2e-4, 1e6), std::sqrt(3.0) / 4.0 * 1e6 * 2e-4);
}

TEST(Springs, EdgesUniqueSortedAndSummedOverSharingTets) {
  std::vector<Vec3> p;
  std::vector<Tet> t;
  kuhn_block(2, p, t);
  const SpringNetwork net = springs_from_tets(p, t, 1.0);
  // Every spring a < b, strictly increasing (a, b): each edge once, fixed order.
  for (size_t s = 0; s < net.springs.size(); ++s) {
    EXPECT_LT(net.springs[s].a, net.springs[s].b);
    if (s > 0) {
      const auto prev = std::make_pair(net.springs[s - 1].a, net.springs[s - 1].b);
      EXPECT_LT(prev, std::make_pair(net.springs[s].a, net.springs[s].b));
    }
    EXPECT_NEAR(net.springs[s].rest_length, (p[static_cast<size_t>(net.springs[s].b)] - p[static_cast<size_t>(net.springs[s].a)]).norm(), 1e-15);
  }
  // Edge count of the Kuhn 2×2×2 block: 54 axis + 36 face diagonals + 8 body diagonals.
  EXPECT_EQ(net.springs.size(), 98u);
  const double k0 = lloyd_tet_spring_stiffness(1.0 / 6.0, 1.0);
  auto k_of = [&](int a, int b) {
    for (const Spring& s : net.springs)
      if (s.a == std::min(a, b) && s.b == std::max(a, b)) return s.stiffness;
    return -1.0;
  };
  // Interior axis edge (0,1,1)–(1,1,1): in 6 tets of 4 cubes; body diagonal: 6 tets of 1 cube;
  // a face diagonal inside the block (0,0,1)–(1,1,1): 2 tets in each of 2 cubes.
  EXPECT_NEAR(k_of(grid_node(2, 0, 1, 1), grid_node(2, 1, 1, 1)), 6 * k0, 1e-14);
  EXPECT_NEAR(k_of(grid_node(2, 0, 0, 0), grid_node(2, 1, 1, 1)), 6 * k0, 1e-14);
  EXPECT_NEAR(k_of(grid_node(2, 0, 0, 1), grid_node(2, 1, 1, 1)), 4 * k0, 1e-14);
  // A corner axis edge of the block, (0,0,0)–(1,0,0): only the 2 tets of one cube.
  EXPECT_NEAR(k_of(grid_node(2, 0, 0, 0), grid_node(2, 1, 0, 0)), 2 * k0, 1e-14);
}

// VERIFICATION.md D, exact lattice check.
TEST(Springs, KuhnLatticeAffineStiffnessMatchesVerificationD) {
  std::vector<Vec3> p;
  std::vector<Tet> t;
  kuhn_block(1, p, t);
  // One cube's six tets: each adds its k to its own edges, so the per-cell sum
  // over the periodic lattice is the sum over this cube's network.
  const SpringNetwork cell = springs_from_tets(p, t, 1.0);
  const Eigen::Matrix<double, 6, 6> c = affine_strain_stiffness(cell, 1.0);
  const double tol = 0.5e-5;  // the printed 5 digits
  EXPECT_NEAR(c(0, 0), 1.52391, tol);
  EXPECT_NEAR(c(0, 1), 0.50797, tol);
  EXPECT_NEAR(c(3, 3), 0.50797, tol);
  EXPECT_NEAR(c(0, 3), 0.25398, tol);
  EXPECT_NEAR(c(0, 4), 0.50797, tol);
  EXPECT_NEAR(c(0, 5), 0.50797, tol);
  // The whole matrix, derived by hand: per cell 6 axis edges per axis (k0 each,
  // |b|² = 1), 4 face diagonals (+,+) per coordinate plane (|b|² = 2, n⁴ terms ¼)
  // and 6 body diagonals (|b|² = 3, n⁴ terms 1/9), so C/k0 = 2 (body, all
  // entries) + 6 δ on C_iiii + 2 on every entry whose indices lie in one plane.
  const double k0 = lloyd_tet_spring_stiffness(1.0 / 6.0, 1.0);
  Eigen::Matrix<double, 6, 6> m = Eigen::Matrix<double, 6, 6>::Constant(2.0);
  for (int i = 0; i < 3; ++i) m(i, i) += 6.0;
  const int planes[3][3] = {{0, 1, 5}, {0, 2, 4}, {1, 2, 3}};  // Voigt indices of xy, xz, yz
  for (const auto& pl : planes)
    for (int i : pl)
      for (int j : pl) m(i, j) += 2.0;
  EXPECT_LT((c - k0 * m).cwiseAbs().maxCoeff(), 1e-14);

  const double ex = uniaxial_modulus(c, Vec3::UnitX());
  const Eigen::Matrix<double, 6, 6> s = c.inverse();
  const double nu_xy = -s(1, 0) / s(0, 0);
  const double e111 = uniaxial_modulus(c, Vec3(1, 1, 1));
  std::printf("Kuhn lattice: C11 %.5f C12 %.5f C44 %.5f C14 %.5f C15 %.5f; E_x %.5f nu_xy %.5f E_111 %.5f\n",
              c(0, 0), c(0, 1), c(3, 3), c(0, 3), c(0, 4), ex, nu_xy, e111);
  EXPECT_NEAR(ex, 0.81638, tol);
  EXPECT_NEAR(nu_xy, 0.07143, tol);
  EXPECT_NEAR(e111, 2.85732, tol);
}

Eigen::Matrix3d random_strain(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix3d e;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) e(i, j) = u(rng);
  return 0.5 * (e + e.transpose());
}

Eigen::Matrix<double, 6, 1> voigt_engineering(const Eigen::Matrix3d& e) {
  Eigen::Matrix<double, 6, 1> v;
  v << e(0, 0), e(1, 1), e(2, 2), 2 * e(1, 2), 2 * e(0, 2), 2 * e(0, 1);
  return v;
}

// VERIFICATION.md D: the spring-net energy under any affine strain equals
// ½ ε:C:ε (per cell) to round-off. The linearised energy ½ uᵀK₀u (K₀ the
// assembled tangent at rest) is exactly quadratic; the nonlinear energy agrees
// to O(|ε|) relative.
TEST(Springs, AffineStrainEnergyEqualsHalfEpsCEps) {
  const int n = 3;
  std::vector<Vec3> p;
  std::vector<Tet> t;
  kuhn_block(n, p, t);
  const SpringNetwork net = springs_from_tets(p, t, 1.0);
  std::vector<Vec3> pc;
  std::vector<Tet> tc;
  kuhn_block(1, pc, tc);
  const Eigen::Matrix<double, 6, 6> c = affine_strain_stiffness(springs_from_tets(pc, tc, 1.0), 1.0);
  const Eigen::SparseMatrix<double> k0 = tangent_stiffness(net, net.rest_positions);
  const double cells = n * n * n;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Matrix3d eps = random_strain(rng);
    // Add an infinitesimal rotation: it must not change the linearised energy.
    Eigen::Matrix3d w;
    const Vec3 om(u(rng), u(rng), u(rng));
    w << 0, -om.z(), om.y(), om.z(), 0, -om.x(), -om.y(), om.x(), 0;
    Eigen::VectorXd disp(3 * static_cast<Eigen::Index>(p.size()));
    for (size_t v = 0; v < p.size(); ++v) disp.segment<3>(3 * static_cast<Eigen::Index>(v)) = (eps + w) * p[v];
    const double lin = 0.5 * disp.dot(k0 * disp);
    const Eigen::Matrix<double, 6, 1> ev = voigt_engineering(eps);
    const double expected = 0.5 * ev.dot(c * ev) * cells;
    ASSERT_NEAR(lin, expected, 1e-12 * expected) << "trial " << trial;

    // Nonlinear energy at a small scale s: E(s) = s² E₂ + O(s³).
    const double sc = 1e-6;
    std::vector<Vec3> x(p.size());
    for (size_t v = 0; v < p.size(); ++v) x[v] = p[v] + sc * (eps * p[v]);
    const double nonlin = spring_energy(net, x) / (sc * sc);
    ASSERT_NEAR(nonlin, expected, 1e-4 * expected) << "trial " << trial;
  }
}

// Forces are −∂E/∂x and the tangent is ∂(−f)/∂x (central differences), at
// random large deformations (springs in tension and in compression), with anchors.
TEST(Springs, ForcesAndTangentAreDerivativesOfEnergy) {
  std::vector<Vec3> p;
  std::vector<Tet> t;
  kuhn_block(2, p, t);
  SpringNetwork net = springs_from_tets(p, t, 2.5);
  net.anchors = {{0, 0.3}, {7, 1.1}, {26, 0.05}};
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 0.2);
  TangentStiffness tangent(net);
  for (int trial = 0; trial < 5; ++trial) {
    std::vector<Vec3> x = p;
    for (Vec3& q : x) q += Vec3(g(rng), g(rng), g(rng));
    std::vector<Vec3> f;
    spring_forces(net, x, f);
    tangent.assemble(net, x);
    const Eigen::MatrixXd k = Eigen::MatrixXd(tangent.matrix());
    EXPECT_LT((k - k.transpose()).cwiseAbs().maxCoeff(), 1e-12);
    const double h = 1e-6;
    double fmax = 0, kmax = 0;
    for (const Vec3& q : f) fmax = std::max(fmax, q.cwiseAbs().maxCoeff());
    kmax = k.cwiseAbs().maxCoeff();
    for (size_t v = 0; v < x.size(); ++v)
      for (int j = 0; j < 3; ++j) {
        std::vector<Vec3> xp = x, xm = x;
        xp[v](j) += h;
        xm[v](j) -= h;
        const double de = (spring_energy(net, xp) - spring_energy(net, xm)) / (2 * h);
        ASSERT_NEAR(-de, f[v](j), 1e-6 * fmax) << "node " << v << " axis " << j;
        std::vector<Vec3> fp, fm;
        spring_forces(net, xp, fp);
        spring_forces(net, xm, fm);
        for (size_t w = 0; w < x.size(); ++w)
          for (int i = 0; i < 3; ++i) {
            const double dk = -(fp[w](i) - fm[w](i)) / (2 * h);
            ASSERT_NEAR(dk, k(3 * static_cast<Eigen::Index>(w) + i, 3 * static_cast<Eigen::Index>(v) + j), 1e-6 * kmax);
          }
      }
  }
}

// VERIFICATION.md D: a 12³ Kuhn block under uniaxial stress along x reaches
// E_x = 0.81638 E within 5 %. Ends: u_x prescribed (0 and δ), free to slide
// laterally; three pins remove the lateral rigid modes (translations in y, z
// and the rotation about x), none of which the homogeneous solution needs.
TEST(Springs, BlockUnderUniaxialStressReachesEx) {
  const int n = 12;
  std::vector<Vec3> p;
  std::vector<Tet> t;
  kuhn_block(n, p, t);
  const SpringNetwork net = springs_from_tets(p, t, 1.0);
  const double strain = 1e-6;
  std::vector<FixedDof> fixed;
  for (int k = 0; k <= n; ++k)
    for (int j = 0; j <= n; ++j) {
      fixed.push_back({grid_node(n, 0, j, k), 0, 0.0});
      fixed.push_back({grid_node(n, n, j, k), 0, strain * n});
    }
  fixed.push_back({grid_node(n, 0, 0, 0), 1, 0.0});
  fixed.push_back({grid_node(n, 0, 0, 0), 2, 0.0});
  fixed.push_back({grid_node(n, 0, n, 0), 2, 0.0});
  const StaticSolveResult r = solve_static(net, {}, fixed);
  ASSERT_TRUE(r.converged) << "residual " << r.residual_norm;
  double force = 0.0, force0 = 0.0;
  for (int k = 0; k <= n; ++k)
    for (int j = 0; j <= n; ++j) {
      force += r.reactions[static_cast<size_t>(grid_node(n, n, j, k))].x();
      force0 += r.reactions[static_cast<size_t>(grid_node(n, 0, j, k))].x();
    }
  EXPECT_NEAR(force, -force0, 1e-9 * std::abs(force));  // the block is in equilibrium
  const double ex = force / (n * n) / strain;
  std::printf("12^3 Kuhn block: E_x = %.5f E (lattice 0.81638 E, %+.2f %%), %d Newton iterations\n", ex,
              100.0 * (ex / 0.81638 - 1.0), r.iterations);
  EXPECT_NEAR(ex, 0.81638, 0.05 * 0.81638);
}

// Geometrically nonlinear equilibrium with a closed form: a node hung from
// two springs of rest length L from (±w, 0, 0), rest at (0, −h0, 0), pulled
// down by F. At depth y: 2 k (ℓ − L) y/ℓ = F, ℓ = √(w² + y²).
TEST(Springs, StaticSolveMatchesTwoSpringTruss) {
  const double w = 0.3, h0 = 0.1, k = 40.0, force = 25.0;
  SpringNetwork net;
  net.rest_positions = {Vec3(-w, 0, 0), Vec3(w, 0, 0), Vec3(0, -h0, 0)};
  const double len = std::hypot(w, h0);
  net.springs = {{0, 2, len, k}, {1, 2, len, k}};
  std::vector<FixedDof> fixed;
  for (int v = 0; v < 2; ++v)
    for (int j = 0; j < 3; ++j) fixed.push_back({v, j, 0.0});
  fixed.push_back({2, 2, 0.0});
  std::vector<Vec3> fext(3, Vec3::Zero());
  fext[2] = Vec3(0, -force, 0);
  const StaticSolveResult r = solve_static(net, fext, fixed);
  ASSERT_TRUE(r.converged);
  // Bisection for the depth.
  auto eq = [&](double y) { const double l = std::hypot(w, y); return 2 * k * (l - len) * y / l - force; };
  double lo = h0, hi = 10.0;
  for (int i = 0; i < 200; ++i) {
    const double mid = 0.5 * (lo + hi);
    (eq(mid) > 0 ? hi : lo) = mid;
  }
  EXPECT_NEAR(-r.positions[2].y(), 0.5 * (lo + hi), 1e-10);
  EXPECT_NEAR(r.positions[2].x(), 0.0, 1e-12);
  // Reactions balance the load.
  EXPECT_NEAR(r.reactions[0].y() + r.reactions[1].y(), force, 1e-9 * force);
  EXPECT_GT(-r.positions[2].y(), 2 * h0);  // a large deflection, not a linear one
  EXPECT_GT(r.iterations, 2);
  // Warm start from the solution: already converged, nothing to do.
  const StaticSolveResult again = solve_static(net, fext, fixed, {}, r.positions);
  EXPECT_TRUE(again.converged);
  EXPECT_EQ(again.iterations, 0);
  EXPECT_EQ(again.positions[2], r.positions[2]);
  // A warm start elsewhere reaches the same equilibrium; fixed dofs are reset.
  std::vector<Vec3> guess = r.positions;
  guess[2] += Vec3(0.01, 0.05, 0.0);
  guess[0] += Vec3(1.0, 1.0, 1.0);
  const StaticSolveResult warm = solve_static(net, fext, fixed, {}, guess);
  ASSERT_TRUE(warm.converged);
  EXPECT_NEAR((warm.positions[2] - r.positions[2]).norm(), 0.0, 1e-10);
  EXPECT_EQ(warm.positions[0], net.rest_positions[0]);
}

// An axial chain with a tip load: each spring stretches by F/k_i exactly.
TEST(Springs, StaticSolveChainStretchesByForceOverStiffness) {
  SpringNetwork net;
  const std::vector<double> ks = {10.0, 3.0, 7.5, 1.0};
  for (size_t i = 0; i <= ks.size(); ++i) net.rest_positions.emplace_back(0.5 * static_cast<double>(i), 0, 0);
  for (size_t i = 0; i < ks.size(); ++i) net.springs.push_back({static_cast<int>(i), static_cast<int>(i + 1), 0.5, ks[i]});
  std::vector<FixedDof> fixed = {{0, 0, 0.0}};
  for (size_t i = 0; i <= ks.size(); ++i) {
    fixed.push_back({static_cast<int>(i), 1, 0.0});
    fixed.push_back({static_cast<int>(i), 2, 0.0});
  }
  std::vector<Vec3> fext(net.rest_positions.size(), Vec3::Zero());
  fext.back() = Vec3(2.0, 0, 0);
  const StaticSolveResult r = solve_static(net, fext, fixed);
  ASSERT_TRUE(r.converged);
  double x = 0.0;
  for (size_t i = 0; i < ks.size(); ++i) {
    x += 0.5 + 2.0 / ks[i];
    EXPECT_NEAR(r.positions[i + 1].x(), x, 1e-12);
  }
  EXPECT_NEAR(r.reactions[0].x(), -2.0, 1e-12);
}

TEST(Springs, BadInputThrowsInputErrorNamingTheField) {
  std::vector<Vec3> p = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1)};
  auto where_of = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const InputError& e) {
      return e.where();
    }
    return std::string("no throw");
  };
  EXPECT_NE(where_of([&] { springs_from_tets(p, {{0, 1, 2, 3}}, -1.0); }).find("youngs_modulus"), std::string::npos);
  EXPECT_NE(where_of([&] { springs_from_tets(p, {{0, 1, 2, 3}}, NAN); }).find("youngs_modulus"), std::string::npos);
  EXPECT_NE(where_of([&] { springs_from_tets(p, {{0, 1, 2, 4}}, 1.0); }).find("tet 0"), std::string::npos);
  EXPECT_NE(where_of([&] { springs_from_tets(p, {{0, 1, 2, 3}, {0, 1, 1, 3}}, 1.0); }).find("tet 1"), std::string::npos);
  std::vector<Vec3> flat = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(1, 1, 0)};
  EXPECT_NE(where_of([&] { springs_from_tets(flat, {{0, 1, 2, 3}}, 1.0); }).find("tet 0"), std::string::npos);
  const SpringNetwork net = springs_from_tets(p, {{0, 1, 2, 3}}, 1.0);
  EXPECT_NE(where_of([&] { solve_static(net, {}, {{4, 0, 0.0}}); }).find("fixed[0].node"), std::string::npos);
  EXPECT_NE(where_of([&] { solve_static(net, {}, {{0, 3, 0.0}}); }).find("fixed[0].axis"), std::string::npos);
  EXPECT_NE(where_of([&] { solve_static(net, {}, {{0, 1, 0.0}, {0, 1, 0.0}}); }).find("fixed[1]"), std::string::npos);
  EXPECT_NE(where_of([&] { solve_static(net, {}, {{0, 1, NAN}}); }).find("fixed[0].displacement"), std::string::npos);
  EXPECT_NE(where_of([&] { solve_static(net, {Vec3::Zero()}, {}); }).find("external_forces"), std::string::npos);
  EXPECT_NE(where_of([&] { solve_static(net, {}, {}, {}, {Vec3::Zero()}); }).find("initial_positions"), std::string::npos);
}

}  // namespace
}  // namespace endo::anatomy
