// Selected inversion: the entries of A⁻¹ on the sparsity pattern of a sparse
// symmetric positive definite A, without forming A⁻¹ (issue 4: the wall's
// compliance blocks for condense_wall, wall_response.h).
//
// With P A Pᵀ = L Lᵀ (P a fill-reducing permutation, L the Cholesky factor),
// Z = (P A Pᵀ)⁻¹ satisfies Z L = L⁻ᵀ, whose strictly lower part is zero and
// whose diagonal is 1/L_jj. Read column by column from the last one back this
// is the Takahashi recurrence (Takahashi, Fagan & Chen 1973, "Formation of a
// sparse bus impedance matrix and its application to short circuit study",
// PICA; Erisman & Tinney 1975, "On computing certain elements of the inverse of
// a sparse matrix", CACM 18(3):177), here in its LLᵀ form:
//     Z_ij = −(Σ_{k ∈ struct(L_:j), k > j} Z_ik L_kj) / L_jj    (i ∈ struct(L_:j), i > j)
//     Z_jj = (1/L_jj − Σ_{k > j} L_kj Z_kj) / L_jj.
// Every Z_ik the sum needs lies on the pattern of L (the pattern of column j
// below any of its rows k is contained in the pattern of column k: the
// elimination tree's path closure), so the recurrence never leaves that pattern,
// and the pattern of A lies inside the pattern of L + Lᵀ.
//
// CHOLMOD analyses A (fill-reducing ordering, supernodal pattern); the
// numerical factorisation (right-looking supernodal Cholesky) and the
// recurrence run here on that pattern with Eigen's dense kernels, which are
// several times faster than the reference BLAS CHOLMOD links on Debian. The
// recurrence is taken in its block form (Lin, Yang, Meza, Lu, Ying & E 2011,
// "SelInv — an algorithm for selected inversion of a sparse symmetric
// matrix", ACM TOMS 37(4):40, Alg. 2): for a supernode J (columns J, rows R below them, L_JJ dense lower
// triangular, L_RJ dense), with U = L_RJ L_JJ⁻¹,
//     Z_RJ = −Z_RR U,     Z_JJ = L_JJ⁻ᵀ L_JJ⁻¹ − Uᵀ Z_RJ,
// supernodes taken from the last to the first. Z_RR is gathered from the
// ancestors' blocks, which are already final; Z overwrites L in place (a
// supernode's L is not read once it is done), so the memory is one factor.
// The cost is of the order of the factorisation's.
//
// Allocates and may throw: a bake-time tool.
#pragma once

#include <cstdint>
#include <string>

#include <Eigen/SparseCore>

namespace endo::contact {

struct SelectedInverseOptions {
  // A pivot L_jj² at or below this fraction of A's diagonal entry of the same
  // row counts as zero: the matrix is numerically singular (e.g. a spring
  // network with rigid-body modes factorises to pivots of round-off size,
  // ~1e-16 of the diagonal, which need not come out negative).
  double min_relative_pivot = 1e-12;
  // When A is made of dense b×b blocks (b = 3: the node blocks of a spring
  // network), the ordering is computed on the graph of the blocks (b² times
  // smaller) and expanded. 1: order A's own graph. Ignored unless b divides n.
  int block_size = 1;
};

struct SelectedInverseInfo {
  std::int64_t factor_nonzeros = 0;  // entries of the supernodal factor (explicit zeros of amalgamation included)
  std::int64_t simplicial_nonzeros = 0;  // nonzeros of the exact Cholesky pattern, diagonal included
  double factor_flops = 0.0;         // CHOLMOD's flop count of the factorisation
  std::string ordering;              // the fill-reducing ordering CHOLMOD chose ("AMD", "METIS", ...)
  int supernodes = 0;
  int largest_front = 0;             // largest supernode row count
  double min_relative_pivot = 0.0;   // min_j L_jj² / A_jj (in the factor's order)
};

// Z = A⁻¹ on the pattern of A: the result has A's sparsity pattern exactly
// (same outer/inner indices), each stored entry (i, j) holding (A⁻¹)_ij.
// A must be square, symmetric and positive definite; only its lower triangle
// (row ≥ column) is read, so both triangles or the lower one may be stored
// (the upper triangle's pattern still receives (A⁻¹)_ij by symmetry).
// Throws endo::InputError naming `where` for a non-square matrix, a
// non-finite entry, or a matrix that is not (numerically) positive definite
// (reporting the pivot's row in A's numbering).
Eigen::SparseMatrix<double> selected_inverse(const Eigen::SparseMatrix<double>& A,
                                             const SelectedInverseOptions& options = {},
                                             SelectedInverseInfo* info = nullptr,
                                             const std::string& where = "selected_inverse");

}  // namespace endo::contact
