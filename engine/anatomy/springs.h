// Spring networks on tetrahedral meshes, spring constants from linear FEM.
//
// Seed 1 II.A: the vessel wall is "dispersed into many tetrahedral meshes with
// springs in their edges", the spring coefficients derived from linear FEM
// (Lloyd, Székely & Harders 2007, "Identification of spring parameters for
// deformable object simulation", IEEE TVCG 13(5)). VERIFICATION.md D gives the
// formulas and the known answers this module reproduces.
//
// What this module offers:
//   - Lloyd's spring constants for a tetrahedron and for a membrane triangle;
//   - SpringNetwork (springs on edges + zero-length anchor springs to the rest
//     position) built from a tet mesh, each unique edge once;
//   - the network's energy, internal forces and sparse tangent stiffness for
//     given positions (geometrically nonlinear springs), with a reusable
//     tangent pattern so repeated assembly does not allocate;
//   - the affine-strain (Cauchy–Born) stiffness tensor of a lattice cell;
//   - a static solve (Newton with line search, Eigen SimplicialLDLT) with
//     Dirichlet degrees of freedom.
//
// Units: SI. Positions in m, Young's modulus in Pa, stiffness in N/m, forces in N.
#pragma once

#include <array>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include "engine/anatomy/mesh.h"

namespace endo::anatomy {

using Tet = std::array<int, 4>;

// Lloyd et al. 2007 (VERIFICATION.md D): spring constant contributed by one
// tetrahedron to each of its six edges, k = (2√2/25)·E·l, with l the edge of
// the regular tetrahedron of the same volume, l = (12 V/√2)^(1/3).
// (Least-squares match of the linear-FEM stiffness of a regular tet at ν = ¼.)
double lloyd_tet_spring_stiffness(double tet_volume, double youngs_modulus);

// Lloyd et al. 2007 (VERIFICATION.md D): spring constant of each edge of an
// equilateral membrane triangle of thickness t, k = (√3/4)·E·t (exact at ν = ⅓).
double lloyd_triangle_spring_stiffness(double thickness, double youngs_modulus);

struct Spring {
  int a = 0;
  int b = 0;
  double rest_length = 0.0;  // m
  double stiffness = 0.0;    // N/m
};

// Zero-rest-length spring from a node to that node's rest position (a tether
// to the surrounding tissue, or a soft pin).
struct Anchor {
  int node = 0;
  double stiffness = 0.0;  // N/m
};

struct SpringNetwork {
  std::vector<Eigen::Vector3d> rest_positions;
  std::vector<Spring> springs;
  std::vector<Anchor> anchors;
};

// Signed volume of tet (p0, p1, p2, p3): positive when p3 is on the side of
// (p1 − p0) × (p2 − p0).
double tet_signed_volume(const Vec3& p0, const Vec3& p1, const Vec3& p2, const Vec3& p3);

// Springs on the unique edges of a tet mesh. Each tet adds
// lloyd_tet_spring_stiffness(|V|, E) to its six edges (so an edge's k is summed
// over the tets that share it). Edges are listed once, ordered by (min, max)
// node index; a < b in every spring. Rest lengths from `points`.
// Throws InputError for a node index out of range, a repeated node in a tet,
// a tet of zero or non-finite volume, or E not positive and finite.
SpringNetwork springs_from_tets(const std::vector<Vec3>& points, const std::vector<Tet>& tets,
                                double youngs_modulus);

// Potential energy ½ Σ k (|x_b − x_a| − L)² + ½ Σ k_anchor |x − X|²  (J).
double spring_energy(const SpringNetwork& net, const std::vector<Vec3>& positions);

// Internal forces f = −∂E/∂x (N), one per node; `forces` is resized and
// overwritten (no allocation once it has the right size). Spring force on a:
// k (|d| − L) d/|d| with d = x_b − x_a (a pulled towards b when stretched).
void spring_forces(const SpringNetwork& net, const std::vector<Vec3>& positions,
                   std::vector<Vec3>& forces);

// Tangent stiffness K = ∂²E/∂x² (3n × 3n, both triangles stored). Per spring
// block k [(1 − L/|d|) I + (L/|d|) n nᵀ] (n = d/|d|), which is indefinite in
// compression (|d| < L); anchors add k I. The pattern always holds the 3×3
// diagonal block of every node, so Dirichlet rows can be replaced in place.
//
// TangentStiffness keeps the pattern and the value offsets of every block, so
// assemble() after the first build refills values without allocating.
class TangentStiffness {
 public:
  explicit TangentStiffness(const SpringNetwork& net);
  // Recompute values for `positions` (same network as the constructor's).
  void assemble(const SpringNetwork& net, const std::vector<Vec3>& positions);
  const Eigen::SparseMatrix<double>& matrix() const { return matrix_; }
  Eigen::SparseMatrix<double>& matrix() { return matrix_; }

 private:
  Eigen::SparseMatrix<double> matrix_;
  // Per spring: value offset of the block's first entry (row 3r, column 3c)
  // for the blocks (a,a), (b,a), (a,b), (b,b); the entry (3r+i, 3c+j) is at
  // offset + i + j·(3·degree(c)).
  std::vector<std::array<int, 4>> spring_offsets_;
  // Per node v: value offset of the entry (3v, 3v).
  std::vector<int> diagonal_offsets_;
};

// Convenience: the tangent as a fresh matrix.
Eigen::SparseMatrix<double> tangent_stiffness(const SpringNetwork& net,
                                              const std::vector<Vec3>& positions);

// Affine-strain (Cauchy–Born) stiffness of a network cell in Voigt notation:
// C_ijkl = Σ_springs k |b|² n_i n_j n_k n_l / cell_volume (b the rest edge
// vector, n = b/|b|; VERIFICATION.md D). Voigt order (xx, yy, zz, yz, xz, xy),
// for stress σ_V = C ε_V with engineering shear strains γ = 2ε; for this
// tensor the Voigt entries are the tensor entries. Under a small affine
// displacement u = ε x the linearised network energy is ½ ε:C:ε · cell_volume.
// Anchors are not part of the lattice and are ignored.
Eigen::Matrix<double, 6, 6> affine_strain_stiffness(const SpringNetwork& net, double cell_volume);

// A prescribed displacement (from the rest position) of one coordinate.
struct FixedDof {
  int node = 0;
  int axis = 0;  // 0 = x, 1 = y, 2 = z
  double displacement = 0.0;  // m
};

struct StaticSolveOptions {
  int max_iterations = 30;          // Newton iterations (1 = one linear solve from the start)
  double relative_tolerance = 1e-10;  // on |free residual| / reference force
  int max_line_search_halvings = 20;
};

struct StaticSolveResult {
  std::vector<Vec3> positions;
  std::vector<Vec3> reactions;  // force the supports apply at fixed dofs (0 elsewhere), N
  int iterations = 0;
  double residual_norm = 0.0;   // |f_ext + f_int| over free dofs at the end, N
  bool converged = false;
};

// Static equilibrium f_int(x) + f_ext = 0 on the free dofs, with the fixed dofs
// at rest + displacement. Newton's method on the total potential
// E(x) − f_ext·(x − X), each step solved with Eigen's SimplicialLDLT (fixed
// rows/columns replaced by identity), backtracking on the potential.
// `external_forces` is empty (none) or one per node (dead loads). Starts from
// `initial_positions` (empty = the rest positions; e.g. the previous solution
// for a warm start) with the fixed dofs overwritten by their prescribed values.
// Converged when |residual| ≤ max(relative_tolerance · max(|f_ext|, |initial
// residual|), round-off floor 100 ε |x|_max √(Σ k²)).
// Throws InputError for a bad fixed dof (node/axis out of range, repeated,
// non-finite), a wrong external-force or initial-position count, or non-finite values.
StaticSolveResult solve_static(const SpringNetwork& net, const std::vector<Vec3>& external_forces,
                               const std::vector<FixedDof>& fixed,
                               const StaticSolveOptions& options = {},
                               const std::vector<Vec3>& initial_positions = {});

}  // namespace endo::anatomy
