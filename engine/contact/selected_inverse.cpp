#include "engine/contact/selected_inverse.h"

#include <algorithm>
#include <cmath>
#include <new>
#include <stdexcept>
#include <vector>

#include <cholmod.h>
#include <Eigen/Core>

#include "engine/error.h"

namespace endo::contact {

namespace {

using MatMap = Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>;

size_t sz(long i) { return static_cast<size_t>(i); }

// cholmod_common and the factor, released on every path out.
struct Cholmod {
  cholmod_common cc{};
  cholmod_factor* L = nullptr;
  Cholmod() { cholmod_start(&cc); }
  ~Cholmod() {
    if (L) cholmod_free_factor(&L, &cc);
    cholmod_finish(&cc);
  }
  Cholmod(const Cholmod&) = delete;
  Cholmod& operator=(const Cholmod&) = delete;
};

std::string ordering_name(int ordering) {
  switch (ordering) {
    case CHOLMOD_NATURAL: return "natural";
    case CHOLMOD_GIVEN: return "given";
    case CHOLMOD_AMD: return "AMD";
    case CHOLMOD_METIS: return "METIS";
    case CHOLMOD_NESDIS: return "NESDIS";
    case CHOLMOD_COLAMD: return "COLAMD";
    case CHOLMOD_POSTORDERED: return "natural, postordered";
    default: return "unknown (" + std::to_string(ordering) + ")";
  }
}

void check_status(const cholmod_common& cc, const char* call) {
  if (cc.status == CHOLMOD_OUT_OF_MEMORY) throw std::bad_alloc();
  if (cc.status < 0) throw std::runtime_error(std::string("selected_inverse: ") + call + " failed, CHOLMOD status " +
                                              std::to_string(cc.status));
}

}  // namespace

Eigen::SparseMatrix<double> selected_inverse(const Eigen::SparseMatrix<double>& A_in,
                                             const SelectedInverseOptions& options, SelectedInverseInfo* info,
                                             const std::string& where) {
  if (A_in.rows() != A_in.cols()) {
    throw InputError(where, "a " + std::to_string(A_in.rows()) + " × " + std::to_string(A_in.cols()) + " matrix",
                     "a square symmetric positive definite matrix");
  }
  Eigen::SparseMatrix<double> Z = A_in;  // the result: A's pattern, values replaced
  Z.makeCompressed();
  const int n = static_cast<int>(Z.rows());
  if (info) *info = SelectedInverseInfo{};
  if (n == 0) return Z;
  const int* Ap = Z.outerIndexPtr();
  const int* Ai = Z.innerIndexPtr();
  double* Ax = Z.valuePtr();
  std::vector<double> diagonal(sz(n), 0.0);
  for (int j = 0; j < n; ++j) {
    for (int p = Ap[j]; p < Ap[j + 1]; ++p) {
      if (!std::isfinite(Ax[p])) {
        throw InputError(where, "a non-finite entry at (" + std::to_string(Ai[p]) + ", " + std::to_string(j) + ")",
                         "finite entries");
      }
      if (Ai[p] == j) diagonal[sz(j)] += Ax[p];
    }
  }

  // CHOLMOD reads the lower triangle (stype = −1) of a view on Z's arrays
  // (analyse and factorise do not modify their input).
  Cholmod ch;
  ch.cc.print = 0;                         // errors come back as exceptions
  ch.cc.supernodal = CHOLMOD_SUPERNODAL;   // always supernodal: the block recurrence below needs it
  ch.cc.final_asis = 1;                    // keep the factor supernodal LLᵀ
  cholmod_sparse a{};
  a.nrow = sz(n);
  a.ncol = sz(n);
  a.nzmax = sz(Ap[n]);
  a.p = const_cast<int*>(Ap);
  a.i = const_cast<int*>(Ai);
  a.x = Ax;
  a.stype = -1;
  a.itype = CHOLMOD_INT;
  a.xtype = CHOLMOD_REAL;
  a.dtype = CHOLMOD_DOUBLE;
  a.sorted = 0;  // not relied on
  a.packed = 1;
  ch.L = cholmod_analyze(&a, &ch.cc);
  check_status(ch.cc, "cholmod_analyze");
  if (!ch.L) throw std::runtime_error("selected_inverse: cholmod_analyze returned no factor");
  const double lnz = ch.cc.lnz;
  const double flops = ch.cc.fl;
  cholmod_factorize(&a, ch.L, &ch.cc);
  check_status(ch.cc, "cholmod_factorize");
  cholmod_factor* L = ch.L;
  const int* perm = static_cast<const int*>(L->Perm);
  if (ch.cc.status == CHOLMOD_NOT_POSDEF || L->minor < L->n) {
    const int row = L->minor < L->n ? perm[L->minor] : -1;
    throw InputError(where, "a matrix that is not positive definite (non-positive pivot at row " +
                                std::to_string(row) + " of " + std::to_string(n) + ")",
                     "a symmetric positive definite matrix");
  }
  if (!L->is_super || L->itype != CHOLMOD_INT || L->xtype != CHOLMOD_REAL) {
    throw std::runtime_error("selected_inverse: CHOLMOD did not return a real supernodal int factor");
  }
  const int nsuper = static_cast<int>(L->nsuper);
  const int* super = static_cast<const int*>(L->super);  // first column of each supernode, nsuper + 1
  const int* Lpi = static_cast<const int*>(L->pi);       // row-index start of each supernode
  const int* Lpx = static_cast<const int*>(L->px);       // value start of each supernode
  const int* Ls = static_cast<const int*>(L->s);         // row indices (the supernode's own columns first)
  double* Lx = static_cast<double*>(L->x);               // nrow × ncol column-major blocks

  // Pivots against A's diagonal (numerical singularity), the supernode of
  // every column, the largest off-diagonal block.
  std::vector<int> super_of(sz(n));
  double min_pivot = INFINITY;
  int min_pivot_row = -1;
  int max_rows_below = 0;
  int largest_front = 0;
  for (int J = 0; J < nsuper; ++J) {
    const int f = super[J], w = super[J + 1] - f, nr = Lpi[J + 1] - Lpi[J];
    max_rows_below = std::max(max_rows_below, nr - w);
    largest_front = std::max(largest_front, nr);
    const int* rows = Ls + Lpi[J];
    for (int q = 0; q < w; ++q) {
      super_of[sz(f + q)] = J;
      if (rows[q] != f + q) throw std::runtime_error("selected_inverse: unexpected supernode row layout");
      const double d = Lx[Lpx[J] + q + static_cast<long>(q) * nr];
      const double a_jj = diagonal[sz(perm[f + q])];
      const double rel = a_jj > 0.0 ? d * d / a_jj : -1.0;
      if (rel < min_pivot) {
        min_pivot = rel;
        min_pivot_row = perm[f + q];
      }
    }
    for (int q = 1; q < nr; ++q) {
      if (rows[q] <= rows[q - 1]) throw std::runtime_error("selected_inverse: unsorted supernode rows");
    }
  }
  if (!(min_pivot > options.min_relative_pivot)) {
    throw InputError(where, "a numerically singular matrix (pivot " + std::to_string(min_pivot) +
                                " of its diagonal entry at row " + std::to_string(min_pivot_row) + ")",
                     "a symmetric positive definite matrix (pivots above " +
                         std::to_string(options.min_relative_pivot) + " of the diagonal)");
  }

  // Block Takahashi recurrence (header), supernodes from the last to the
  // first; Z overwrites L block by block.
  std::vector<double> y_buf(sz(max_rows_below) * sz(max_rows_below));
  std::vector<int> pos(sz(max_rows_below));  // position of R[p] in the rows of the supernode being gathered
  Eigen::MatrixXd Dinv, U, ZRJ;
  for (int J = nsuper - 1; J >= 0; --J) {
    const int f = super[J], w = super[J + 1] - f, nr = Lpi[J + 1] - Lpi[J], m = nr - w;
    MatMap blk(Lx + Lpx[J], nr, w, Eigen::OuterStride<>(nr));
    Dinv = blk.topRows(w).triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(w, w));
    if (m == 0) {
      blk.topRows(w).noalias() = Dinv.transpose() * Dinv;
      continue;
    }
    U = blk.bottomRows(m);
    blk.topRows(w).triangularView<Eigen::Lower>().solveInPlace<Eigen::OnTheRight>(U);  // U = L_RJ L_JJ⁻¹
    // Gather Z_RR (lower triangle) from the ancestors' blocks, one ancestor
    // supernode K at a time: the rows of R from K's first column on are rows of K.
    const int* R = Ls + Lpi[J] + w;
    MatMap Y(y_buf.data(), m, m, Eigen::OuterStride<>(m));
    for (int q0 = 0; q0 < m;) {
      const int K = super_of[sz(R[q0])];
      const int fK = super[K], lK = super[K + 1], nrK = Lpi[K + 1] - Lpi[K];
      const int* rowsK = Ls + Lpi[K];
      const double* XK = Lx + Lpx[K];
      int q1 = q0;
      while (q1 < m && R[q1] < lK) {
        pos[sz(q1)] = R[q1] - fK;
        ++q1;
      }
      const int* from = rowsK + (lK - fK);
      for (int p = q1; p < m; ++p) {
        from = std::lower_bound(from, rowsK + nrK, R[p]);
        if (from == rowsK + nrK || *from != R[p]) {
          throw std::runtime_error("selected_inverse: factor pattern not closed (row " + std::to_string(R[p]) +
                                   " missing from supernode " + std::to_string(K) + ")");
        }
        pos[sz(p)] = static_cast<int>(from - rowsK);
      }
      for (int q = q0; q < q1; ++q) {
        const double* col = XK + static_cast<long>(R[q] - fK) * nrK;
        for (int p = q; p < m; ++p) Y(p, q) = col[pos[sz(p)]];
      }
      q0 = q1;
    }
    ZRJ.noalias() = -(Y.selfadjointView<Eigen::Lower>() * U);
    blk.topRows(w).noalias() = Dinv.transpose() * Dinv;
    blk.topRows(w).noalias() -= U.transpose() * ZRJ;
    blk.bottomRows(m) = ZRJ;
  }

  // Read Z back onto A's pattern in A's numbering: (A⁻¹)_ij = Z_{π(i), π(j)}.
  std::vector<int> inverse_perm(sz(n));
  for (int k = 0; k < n; ++k) inverse_perm[sz(perm[k])] = k;
  for (int j = 0; j < n; ++j) {
    const int pj = inverse_perm[sz(j)];
    for (int p = Ap[j]; p < Ap[j + 1]; ++p) {
      const int pi = inverse_perm[sz(Ai[p])];
      const int r = std::max(pi, pj), c = std::min(pi, pj);
      const int K = super_of[sz(c)];
      const int fK = super[K], lK = super[K + 1], nrK = Lpi[K + 1] - Lpi[K];
      int local = r - fK;
      if (r >= lK) {
        const int* rowsK = Ls + Lpi[K];
        const int* at = std::lower_bound(rowsK + (lK - fK), rowsK + nrK, r);
        if (at == rowsK + nrK || *at != r) {
          throw std::runtime_error("selected_inverse: entry (" + std::to_string(Ai[p]) + ", " + std::to_string(j) +
                                   ") of A is not on the factor's pattern");
        }
        local = static_cast<int>(at - rowsK);
      }
      Ax[p] = Lx[Lpx[K] + local + static_cast<long>(c - fK) * nrK];
    }
  }

  if (info) {
    info->factor_nonzeros = static_cast<std::int64_t>(L->xsize);
    info->simplicial_nonzeros = static_cast<std::int64_t>(lnz);
    info->factor_flops = flops;
    info->ordering = ordering_name(L->ordering);
    info->supernodes = nsuper;
    info->largest_front = largest_front;
    info->min_relative_pivot = min_pivot;
  }
  return Z;
}

}  // namespace endo::contact
