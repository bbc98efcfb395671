// Selected inversion (engine/contact/selected_inverse.h) against dense inverses,
// and condense_wall on it against the direct route (one factorisation, three
// solves per lumen vertex) it replaced.
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <gtest/gtest.h>

#include "engine/anatomy/springs.h"
#include "engine/anatomy/topology.h"
#include "engine/anatomy/wall.h"
#include "engine/contact/selected_inverse.h"
#include "engine/contact/wall_response.h"
#include "engine/error.h"
#include "tests/anatomy/mesh_fixtures.h"

namespace endo::contact {
namespace {

using SpMat = Eigen::SparseMatrix<double>;
using Triplets = std::vector<Eigen::Triplet<double>>;

// Symmetric matrix from the strictly lower entries `off` (mirrored) plus a
// diagonal making it SPD: |row sum of off| + shift_i, shift_i > 0 (strict
// diagonal dominance), optionally scaled per row/column by s (congruence keeps
// it SPD and spreads the magnitudes).
SpMat assemble(int n, const Triplets& off, std::mt19937_64& rng, bool scale) {
  std::uniform_real_distribution<double> u(0.05, 1.0), lg(-3.0, 3.0);
  std::vector<double> rowsum(static_cast<size_t>(n), 0.0), s(static_cast<size_t>(n), 1.0);
  if (scale)
    for (double& x : s) x = std::pow(10.0, lg(rng));
  Triplets t;
  for (const auto& e : off) {
    rowsum[static_cast<size_t>(e.row())] += std::abs(e.value());
    rowsum[static_cast<size_t>(e.col())] += std::abs(e.value());
  }
  for (const auto& e : off) {
    const double v = e.value() * s[static_cast<size_t>(e.row())] * s[static_cast<size_t>(e.col())];
    t.emplace_back(e.row(), e.col(), v);
    t.emplace_back(e.col(), e.row(), v);
  }
  for (int i = 0; i < n; ++i) {
    const double d = (rowsum[static_cast<size_t>(i)] + u(rng)) * s[static_cast<size_t>(i)] * s[static_cast<size_t>(i)];
    t.emplace_back(i, i, d);
  }
  SpMat A(n, n);
  A.setFromTriplets(t.begin(), t.end());  // duplicates summed
  return A;
}

double value(std::mt19937_64& rng) { return std::uniform_real_distribution<double>(-1.0, 1.0)(rng); }

// Max |Z − A⁻¹| over A's pattern relative to max |A⁻¹| over it; also checks the
// result's pattern is A's.
double pattern_error(const SpMat& A, const SpMat& Z) {
  EXPECT_EQ(Z.rows(), A.rows());
  EXPECT_EQ(Z.nonZeros(), A.nonZeros());
  const Eigen::MatrixXd dense = Eigen::MatrixXd(A).llt().solve(Eigen::MatrixXd::Identity(A.rows(), A.cols()));
  double err = 0.0, scale = 0.0;
  for (int j = 0; j < A.outerSize(); ++j) {
    SpMat::InnerIterator a(A, j), z(Z, j);
    for (; a && z; ++a, ++z) {
      EXPECT_EQ(a.row(), z.row());
      err = std::max(err, std::abs(z.value() - dense(a.row(), j)));
      scale = std::max(scale, std::abs(dense(a.row(), j)));
    }
    EXPECT_FALSE(a || z) << "column " << j;
  }
  return err / scale;
}

enum class Kind { Random, Diagonal, Banded, ArrowLast, ArrowFirst, Disconnected, Grid, BlockSprings };

const char* name(Kind k) {
  switch (k) {
    case Kind::Random: return "random";
    case Kind::Diagonal: return "diagonal";
    case Kind::Banded: return "banded";
    case Kind::ArrowLast: return "arrow (hub last)";
    case Kind::ArrowFirst: return "arrow (hub first)";
    case Kind::Disconnected: return "disconnected blocks";
    case Kind::Grid: return "2D grid";
    case Kind::BlockSprings: return "3x3 blocks";
  }
  return "?";
}

SpMat random_case(Kind kind, int n, std::mt19937_64& rng) {
  Triplets off;
  std::uniform_int_distribution<int> node(0, n - 1);
  switch (kind) {
    case Kind::Random: {
      const int edges = std::uniform_int_distribution<int>(0, 4 * n)(rng);
      for (int e = 0; e < edges; ++e) {
        const int a = node(rng), b = node(rng);
        if (a != b) off.emplace_back(std::max(a, b), std::min(a, b), value(rng));
      }
      break;
    }
    case Kind::Diagonal: break;
    case Kind::Banded: {
      const int bw = std::uniform_int_distribution<int>(1, 6)(rng);
      for (int j = 0; j < n; ++j)
        for (int i = j + 1; i < std::min(n, j + bw + 1); ++i) off.emplace_back(i, j, value(rng));
      break;
    }
    case Kind::ArrowLast:
      for (int i = 0; i + 1 < n; ++i) off.emplace_back(n - 1, i, value(rng));
      break;
    case Kind::ArrowFirst:
      for (int i = 1; i < n; ++i) off.emplace_back(i, 0, value(rng));
      break;
    case Kind::Disconnected: {
      // Random blocks of random sizes, dense or sparse inside, no coupling.
      for (int start = 0; start < n;) {
        const int size = std::min(n - start, std::uniform_int_distribution<int>(1, 12)(rng));
        const double density = std::uniform_real_distribution<double>(0.0, 1.0)(rng);
        for (int j = start; j < start + size; ++j)
          for (int i = j + 1; i < start + size; ++i)
            if (std::uniform_real_distribution<double>(0.0, 1.0)(rng) < density) off.emplace_back(i, j, value(rng));
        start += size;
      }
      break;
    }
    case Kind::Grid: {
      const int w = std::max(1, static_cast<int>(std::sqrt(n)));
      for (int i = 0; i < n; ++i) {
        if ((i + 1) % w != 0 && i + 1 < n) off.emplace_back(i + 1, i, value(rng));
        if (i + w < n) off.emplace_back(i + w, i, value(rng));
      }
      break;
    }
    case Kind::BlockSprings: {
      // Dense 3×3 blocks on the edges of a random node graph (like a spring network).
      const int nodes = n / 3;
      std::uniform_int_distribution<int> pick(0, nodes - 1);
      const int edges = std::uniform_int_distribution<int>(nodes, 3 * nodes)(rng);
      for (int e = 0; e < edges; ++e) {
        const int a = pick(rng), b = pick(rng);
        if (a == b) continue;
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) off.emplace_back(3 * std::max(a, b) + i, 3 * std::min(a, b) + j, value(rng));
      }
      for (int a = 0; a < nodes; ++a)
        for (int j = 0; j < 3; ++j)
          for (int i = j + 1; i < 3; ++i) off.emplace_back(3 * a + i, 3 * a + j, value(rng));
      break;
    }
  }
  // Random symmetric permutation so the structure is not already in order.
  Eigen::VectorXi p = Eigen::VectorXi::LinSpaced(n, 0, n - 1);
  if (kind != Kind::ArrowLast && kind != Kind::ArrowFirst) std::shuffle(p.data(), p.data() + n, rng);
  Triplets permuted;
  for (const auto& e : off) {
    const int r = p[e.row()], c = p[e.col()];
    permuted.emplace_back(std::max(r, c), std::min(r, c), e.value());
  }
  return assemble(n, permuted, rng, std::uniform_int_distribution<int>(0, 1)(rng) == 1);
}

TEST(SelectedInverse, MatchesDenseInverseOnRandomSparseSpdMatrices) {
  std::mt19937_64 rng(20261212);
  const Kind kinds[] = {Kind::Random,       Kind::Diagonal, Kind::Banded, Kind::ArrowLast, Kind::ArrowFirst,
                        Kind::Disconnected, Kind::Grid,     Kind::BlockSprings};
  int cases = 0;
  double worst = 0.0;
  for (int rep = 0; rep < 10; ++rep) {
    for (Kind kind : kinds) {
      const int n = kind == Kind::BlockSprings ? 3 * std::uniform_int_distribution<int>(2, 50)(rng)
                                               : std::uniform_int_distribution<int>(1, 150)(rng);
      const SpMat A = random_case(kind, n, rng);
      SelectedInverseInfo info;
      SelectedInverseOptions options;
      if (kind == Kind::BlockSprings && rep % 2 == 1) options.block_size = 3;  // ordering on the node graph
      const SpMat Z = selected_inverse(A, options, &info);
      const double err = pattern_error(A, Z);
      worst = std::max(worst, err);
      EXPECT_LT(err, 1e-10) << name(kind) << " n = " << n << " case " << cases;
      EXPECT_GE(info.factor_nonzeros, info.simplicial_nonzeros);
      EXPECT_GE(info.simplicial_nonzeros, (A.nonZeros() + n) / 2) << name(kind);  // lower triangle of A at least
      ++cases;
    }
  }
  EXPECT_GE(cases, 80);
  std::printf("%d random cases, worst relative error %.3g\n", cases, worst);
}

TEST(SelectedInverse, MatchesDenseInverseOnLargerBlockGrids) {
  // 3×3 blocks on a 2D grid of nodes with diagonals (deep supernode trees,
  // wide fronts), both orderings.
  std::mt19937_64 rng(5);
  for (int side : {12, 20}) {
    const int nodes = side * side;
    Triplets off;
    auto link = [&](int a, int b) {
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) off.emplace_back(3 * std::max(a, b) + i, 3 * std::min(a, b) + j, value(rng));
    };
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x) {
        const int v = y * side + x;
        if (x + 1 < side) link(v, v + 1);
        if (y + 1 < side) link(v, v + side);
        if (x + 1 < side && y + 1 < side) link(v, v + side + 1);
      }
    for (int a = 0; a < nodes; ++a)
      for (int j = 0; j < 3; ++j)
        for (int i = j + 1; i < 3; ++i) off.emplace_back(3 * a + i, 3 * a + j, value(rng));
    const SpMat A = assemble(3 * nodes, off, rng, true);
    for (int b : {1, 3}) {
      SelectedInverseOptions options;
      options.block_size = b;
      SelectedInverseInfo info;
      const SpMat Z = selected_inverse(A, options, &info);
      EXPECT_LT(pattern_error(A, Z), 1e-10) << side << "² nodes, block size " << b;
      EXPECT_GT(info.supernodes, 1);
      EXPECT_GT(info.simplicial_nonzeros, (A.nonZeros() + A.rows()) / 2);  // fill
    }
  }
}

TEST(SelectedInverse, MatchesDenseInverseOnDenseMatrices) {
  // One wide supernode: the recursive triangular inverse and Gram product of
  // the diagonal block at several depths.
  std::mt19937_64 rng(9);
  for (int n : {47, 49, 97, 230}) {
    Triplets off;
    for (int j = 0; j < n; ++j)
      for (int i = j + 1; i < n; ++i) off.emplace_back(i, j, value(rng));
    const SpMat A = assemble(n, off, rng, true);
    EXPECT_LT(pattern_error(A, selected_inverse(A)), 1e-10) << "n = " << n;
  }
}

TEST(SelectedInverse, LowerTriangleAloneGivesTheSameEntries) {
  std::mt19937_64 rng(7);
  for (int c = 0; c < 10; ++c) {
    const SpMat A = random_case(Kind::Random, 60, rng);
    const SpMat lower = A.triangularView<Eigen::Lower>();
    const SpMat Z = selected_inverse(A), Zl = selected_inverse(lower);
    EXPECT_EQ(Zl.nonZeros(), lower.nonZeros());
    for (int j = 0; j < lower.outerSize(); ++j)
      for (SpMat::InnerIterator it(Zl, j); it; ++it) EXPECT_EQ(it.value(), Z.coeff(it.row(), j));
  }
}

TEST(SelectedInverse, FactorSizeKnownAnswers) {
  std::mt19937_64 rng(3);
  const int n = 200;
  SelectedInverseInfo info;
  selected_inverse(random_case(Kind::Diagonal, n, rng), {}, &info);
  EXPECT_EQ(info.simplicial_nonzeros, n);
  // Tridiagonal and arrow matrices: a fill-reducing order leaves no fill, nnz(L) = 2n − 1.
  Triplets tri;
  for (int i = 0; i + 1 < n; ++i) tri.emplace_back(i + 1, i, value(rng));
  selected_inverse(assemble(n, tri, rng, false), {}, &info);
  EXPECT_EQ(info.simplicial_nonzeros, 2 * n - 1);
  selected_inverse(random_case(Kind::ArrowFirst, n, rng), {}, &info);
  EXPECT_EQ(info.simplicial_nonzeros, 2 * n - 1);
  EXPECT_EQ(info.ordering, "AMD");
}

TEST(SelectedInverse, KnownInverseOfTheOneDimensionalLaplacian) {
  // K = tridiag(−1, 2, −1) of size n: (K⁻¹)_ij = min(i, j)(n + 1 − max(i, j))/(n + 1), 1-based.
  const int n = 500;
  Triplets t;
  for (int i = 0; i < n; ++i) {
    t.emplace_back(i, i, 2.0);
    if (i + 1 < n) {
      t.emplace_back(i + 1, i, -1.0);
      t.emplace_back(i, i + 1, -1.0);
    }
  }
  SpMat K(n, n);
  K.setFromTriplets(t.begin(), t.end());
  const SpMat Z = selected_inverse(K);
  for (int j = 0; j < n; ++j) {
    for (SpMat::InnerIterator it(Z, j); it; ++it) {
      const double r = static_cast<double>(it.row()), c = j;
      const double a = std::min(r, c) + 1.0, b = std::max(r, c) + 1.0;
      const double exact = a * (n + 1 - b) / (n + 1);
      EXPECT_NEAR(it.value(), exact, 1e-10 * exact) << it.row() << ", " << j;
    }
  }
}

TEST(SelectedInverse, RejectsBadMatrices) {
  SpMat rect(3, 4);
  EXPECT_THROW(selected_inverse(rect), InputError);
  // Indefinite.
  Triplets t{{0, 0, 1.0}, {1, 1, 1.0}, {1, 0, 2.0}, {0, 1, 2.0}};
  SpMat A(2, 2);
  A.setFromTriplets(t.begin(), t.end());
  EXPECT_THROW(selected_inverse(A), InputError);
  // Singular (a graph Laplacian: constant null vector), which round-off may
  // leave with a tiny positive last pivot.
  const int n = 40;
  Triplets lap;
  std::mt19937_64 rng(11);
  for (int i = 0; i + 1 < n; ++i) {
    const double k = 1.0 + std::abs(value(rng));
    lap.emplace_back(i, i, k);
    lap.emplace_back(i + 1, i + 1, k);
    lap.emplace_back(i + 1, i, -k);
    lap.emplace_back(i, i + 1, -k);
  }
  SpMat L(n, n);
  L.setFromTriplets(lap.begin(), lap.end());
  try {
    selected_inverse(L, {}, nullptr, "laplacian");
    ADD_FAILURE() << "a singular matrix was accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "laplacian");
    EXPECT_NE(std::string(e.what()).find("singular"), std::string::npos) << e.what();
  }
  // Non-finite entry.
  SpMat B = SpMat(Eigen::MatrixXd::Identity(3, 3).sparseView());
  B.coeffRef(1, 1) = NAN;
  EXPECT_THROW(selected_inverse(B), InputError);
  // A missing diagonal entry (zero pivot).
  SpMat C(2, 2);
  C.insert(0, 0) = 1.0;
  EXPECT_THROW(selected_inverse(C), InputError);
}

// The route condense_wall used before selected inversion: SimplicialLDLT of
// the linearised network and three solves per lumen vertex.
struct DirectBlocks {
  std::vector<Mat3> vertex;
  std::vector<Mat3> edge;
};

DirectBlocks direct_condensation(const anatomy::WallMesh& wall, const anatomy::Topology& lumen) {
  const int nv = wall.lumen_vertex_count;
  const anatomy::SpringNetwork net = anatomy::wall_network(wall);
  const SpMat K = anatomy::tangent_stiffness(net, net.rest_positions);
  Eigen::SimplicialLDLT<SpMat> ldlt(K);
  EXPECT_EQ(ldlt.info(), Eigen::Success);
  DirectBlocks out;
  out.vertex.assign(static_cast<size_t>(nv), Mat3::Zero());
  out.edge.assign(static_cast<size_t>(lumen.edge_count()), Mat3::Zero());
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(K.rows()), u(K.rows());
  for (int j = 0; j < nv; ++j) {
    const auto spokes = lumen.edges_of_vertex(j);
    const auto others = lumen.neighbors_of_vertex(j);
    for (int a = 0; a < 3; ++a) {
      rhs.setZero();
      rhs[3 * j + a] = 1.0;
      u = ldlt.solve(rhs);
      out.vertex[static_cast<size_t>(j)].col(a) = u.segment<3>(3 * j);
      for (size_t s = 0; s < spokes.size(); ++s)
        if (others[s] < j) out.edge[static_cast<size_t>(spokes[s])].col(a) = u.segment<3>(3 * others[s]);
    }
  }
  return out;
}

double block_error(const Mat3& got, const Mat3& want) {
  return (got - want).cwiseAbs().maxCoeff() / want.cwiseAbs().maxCoeff();
}

void expect_condensation_matches_direct(const anatomy::TriangleMesh& mesh, const std::vector<double>& thickness,
                                        const anatomy::WallParams& params, const char* label) {
  const anatomy::Topology topology = anatomy::build_topology(mesh);
  const anatomy::WallMesh wall = anatomy::build_wall(mesh, thickness, params);
  const CondensedWall cw = condense_wall(wall, topology);
  const DirectBlocks ref = direct_condensation(wall, topology);
  ASSERT_EQ(cw.vertex_compliance.size(), ref.vertex.size());
  ASSERT_EQ(cw.edge_compliance.size(), ref.edge.size());
  double worst = 0.0;
  for (size_t i = 0; i < ref.vertex.size(); ++i) {
    const double e = block_error(cw.vertex_compliance[i], ref.vertex[i]);
    worst = std::max(worst, e);
    EXPECT_LT(e, 1e-9) << label << " vertex " << i;
    // a_ii = ν_iᵀ C_ii ν_i from the same block.
    const Vec3& nu = cw.vertex_normal[i];
    EXPECT_NEAR(cw.vertex_normal_compliance[i], nu.dot(ref.vertex[i] * nu), 1e-9 * std::abs(nu.dot(ref.vertex[i] * nu)));
  }
  for (size_t e = 0; e < ref.edge.size(); ++e) {
    const double err = block_error(cw.edge_compliance[e], ref.edge[e]);
    worst = std::max(worst, err);
    EXPECT_LT(err, 1e-9) << label << " edge " << e;
    const auto& ab = topology.edge_vertices[e];
    const double want = cw.vertex_normal[static_cast<size_t>(ab[0])].dot(ref.edge[e] * cw.vertex_normal[static_cast<size_t>(ab[1])]);
    EXPECT_NEAR(cw.edge_normal_compliance[e], want, 1e-9 * ref.edge[e].cwiseAbs().maxCoeff()) << label << " edge " << e;
  }
  EXPECT_EQ(cw.thickness, wall.thickness);
  std::printf("%s: %zu vertices, %zu edges, worst block error %.3g\n", label, ref.vertex.size(), ref.edge.size(), worst);
}

TEST(SelectedInverse, CondenseWallMatchesDirectSolves) {
  {
    const anatomy::TriangleMesh sphere = anatomy::fixtures::icosphere(2, 5e-3);
    expect_condensation_matches_direct(sphere, std::vector<double>(sphere.vertices.size(), 1e-3), {},
                                       "icosphere, 1 layer");
  }
  {
    const anatomy::TriangleMesh sphere = anatomy::fixtures::icosphere(1, 4e-3);
    anatomy::WallParams p;
    p.layers = 3;
    p.tether_stiffness_n_per_m = 20.0;
    expect_condensation_matches_direct(sphere, std::vector<double>(sphere.vertices.size(), 0.8e-3), p,
                                       "icosphere, 3 layers");
  }
  {
    // An open tube (side ends free) with thickness varying along it, 2 layers.
    const anatomy::TriangleMesh tube = anatomy::fixtures::open_tube(20, 16, 3e-3, 30e-3);
    std::vector<double> t(tube.vertices.size());
    for (size_t i = 0; i < t.size(); ++i) t[i] = 0.4e-3 + 0.6e-3 * tube.vertices[i].z() / 30e-3;
    anatomy::WallParams p;
    p.layers = 2;
    p.youngs_modulus_pa = 0.5e6;
    expect_condensation_matches_direct(tube, t, p, "tube, 2 layers");
  }
}

TEST(SelectedInverse, CondenseWallIsDeterministic) {
  // The condensed wall feeds the 1 ms step, whose replays must be bit-identical.
  const anatomy::TriangleMesh tube = anatomy::fixtures::open_tube(12, 12, 3e-3, 20e-3);
  const anatomy::Topology topology = anatomy::build_topology(tube);
  const anatomy::WallMesh wall = anatomy::build_wall(tube, std::vector<double>(tube.vertices.size(), 0.6e-3));
  const CondensedWall a = condense_wall(wall, topology), b = condense_wall(wall, topology);
  EXPECT_EQ(a.vertex_compliance, b.vertex_compliance);
  EXPECT_EQ(a.edge_compliance, b.edge_compliance);
  EXPECT_EQ(a.vertex_normal_compliance, b.vertex_normal_compliance);
  EXPECT_EQ(a.edge_normal_compliance, b.edge_normal_compliance);
}

TEST(SelectedInverse, CondenseWallRejectsAnUntetheredNetwork) {
  const anatomy::TriangleMesh sphere = anatomy::fixtures::icosphere(2, 5e-3);
  const anatomy::Topology topology = anatomy::build_topology(sphere);
  anatomy::WallParams p;
  p.tether_stiffness_n_per_m = 0.0;  // free body: six rigid-body modes
  const anatomy::WallMesh wall = anatomy::build_wall(sphere, std::vector<double>(sphere.vertices.size(), 1e-3), p);
  try {
    condense_wall(wall, topology);
    ADD_FAILURE() << "an untethered wall was condensed";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "condense_wall");
    EXPECT_NE(e.expected().find("tethers"), std::string::npos) << e.what();
    EXPECT_NE(e.found().find("singular"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace endo::contact
