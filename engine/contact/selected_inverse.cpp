#include "engine/contact/selected_inverse.h"

#include <algorithm>
#include <cmath>
#include <new>
#include <stdexcept>
#include <vector>

#include <cholmod.h>
#include <Eigen/Cholesky>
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

using BlockRef = Eigen::Ref<Eigen::MatrixXd, 0, Eigen::OuterStride<>>;

// X := X⁻¹ for X lower triangular, in place on the lower triangle (the upper
// one is not touched). Recursive halving, X = [A 0; B C] ⇒
// X⁻¹ = [A⁻¹ 0; −C⁻¹ B A⁻¹ C⁻¹]: w³/3 flops in matrix products (LAPACK's
// dtrtri does the same, Anderson et al. 1999, LAPACK Users' Guide).
void invert_lower(BlockRef X, Eigen::MatrixXd& tmp) {
  const Eigen::Index w = X.rows();
  if (w <= 48) {
    tmp.setIdentity(w, w);
    X.triangularView<Eigen::Lower>().solveInPlace(tmp);
    X.triangularView<Eigen::Lower>() = tmp;
    return;
  }
  const Eigen::Index h = w / 2;
  invert_lower(X.topLeftCorner(h, h), tmp);
  invert_lower(X.bottomRightCorner(w - h, w - h), tmp);
  auto B = X.bottomLeftCorner(w - h, h);
  tmp.noalias() = B * X.topLeftCorner(h, h).triangularView<Eigen::Lower>();
  B.noalias() = -(X.bottomRightCorner(w - h, w - h).triangularView<Eigen::Lower>() * tmp);
}

// X := Xᵀ X for X lower triangular, the (symmetric) result in the lower
// triangle. X = [A 0; B C] ⇒ XᵀX = [AᵀA + BᵀB, BᵀC; CᵀB, CᵀC] (LAPACK's
// dlauum), w³/3 flops.
void lower_gram(BlockRef X, Eigen::MatrixXd& tmp) {
  const Eigen::Index w = X.rows();
  if (w <= 48) {
    tmp.noalias() = X.triangularView<Eigen::Lower>().transpose() * X.triangularView<Eigen::Lower>().toDenseMatrix();
    X.triangularView<Eigen::Lower>() = tmp;
    return;
  }
  const Eigen::Index h = w / 2;
  auto B = X.bottomLeftCorner(w - h, h);
  lower_gram(X.topLeftCorner(h, h), tmp);
  X.topLeftCorner(h, h).selfadjointView<Eigen::Lower>().rankUpdate(B.transpose());  // + BᵀB
  tmp.noalias() = X.bottomRightCorner(w - h, w - h).triangularView<Eigen::Lower>().transpose() * B;
  B = tmp;  // CᵀB
  lower_gram(X.bottomRightCorner(w - h, w - h), tmp);
}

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

  // Symbolic analysis (fill-reducing ordering, supernodal pattern) by CHOLMOD
  // on the lower triangle (stype = −1) of a view on Z's arrays.
  Cholmod ch;
  ch.cc.print = 0;                        // errors come back as exceptions
  ch.cc.supernodal = CHOLMOD_SUPERNODAL;  // the block recurrence below needs supernodes
  auto view = [](const Eigen::SparseMatrix<double>& M) {
    cholmod_sparse v{};
    v.nrow = static_cast<size_t>(M.rows());
    v.ncol = static_cast<size_t>(M.cols());
    v.nzmax = static_cast<size_t>(M.nonZeros());
    v.p = const_cast<int*>(M.outerIndexPtr());
    v.i = const_cast<int*>(M.innerIndexPtr());
    v.x = const_cast<double*>(M.valuePtr());
    v.stype = -1;
    v.itype = CHOLMOD_INT;
    v.xtype = CHOLMOD_REAL;
    v.dtype = CHOLMOD_DOUBLE;
    v.sorted = 0;  // not relied on
    v.packed = 1;
    return v;
  };
  cholmod_sparse a = view(Z);
  const int b = options.block_size;
  std::vector<int> order;  // given fill-reducing ordering (from the block graph), or empty
  std::string order_name;
  if (b > 1 && n % b == 0) {
    // Order the graph of the b×b blocks (AMD and METIS, CHOLMOD keeps the
    // better), then analyse A with that ordering expanded to its entries.
    const int nb = n / b;
    std::vector<Eigen::Triplet<double>> t;
    t.reserve(sz(Ap[n]) / sz(b * b) + sz(nb));
    for (int j = 0; j < n; j += b)
      for (int p = Ap[j]; p < Ap[j + 1]; ++p)
        if (Ai[p] >= j) t.emplace_back(Ai[p] / b, j / b, 1.0);
    for (int k = 0; k < nb; ++k) t.emplace_back(k, k, 1.0);
    Eigen::SparseMatrix<double> G(nb, nb);
    G.setFromTriplets(t.begin(), t.end());
    cholmod_sparse g = view(G);
    cholmod_common gc{};
    cholmod_start(&gc);
    gc.print = 0;
    gc.supernodal = CHOLMOD_SIMPLICIAL;
    gc.nmethods = 2;
    gc.method[0].ordering = CHOLMOD_AMD;
    gc.method[1].ordering = CHOLMOD_METIS;
    cholmod_factor* Lg = cholmod_analyze(&g, &gc);
    if (Lg) {
      order.resize(sz(n));
      const int* pg = static_cast<const int*>(Lg->Perm);
      for (int k = 0; k < nb; ++k)
        for (int d = 0; d < b; ++d) order[sz(b * k + d)] = b * pg[k] + d;
      order_name = ordering_name(Lg->ordering) + " on " + std::to_string(b) + "×" + std::to_string(b) + " blocks";
      cholmod_free_factor(&Lg, &gc);
    }
    const int status = gc.status;
    cholmod_finish(&gc);
    if (status == CHOLMOD_OUT_OF_MEMORY) throw std::bad_alloc();
    // Any other failure on the block graph: order A's own graph below.
  }
  if (!order.empty()) {
    ch.cc.nmethods = 1;
    ch.cc.method[0].ordering = CHOLMOD_GIVEN;
    ch.cc.postorder = 1;
    ch.L = cholmod_analyze_p(&a, order.data(), nullptr, 0, &ch.cc);
  } else {
    ch.L = cholmod_analyze(&a, &ch.cc);  // CHOLMOD's default: AMD, and METIS when AMD fills much
    if (ch.L) order_name = ordering_name(ch.L->ordering);
  }
  check_status(ch.cc, "cholmod_analyze");
  if (!ch.L) throw std::runtime_error("selected_inverse: cholmod_analyze returned no factor");
  const cholmod_factor* L = ch.L;
  if (!L->is_super || L->itype != CHOLMOD_INT) {
    throw std::runtime_error("selected_inverse: CHOLMOD did not return a supernodal int analysis");
  }
  const int* perm = static_cast<const int*>(L->Perm);
  const int nsuper = static_cast<int>(L->nsuper);
  const int* super = static_cast<const int*>(L->super);  // first column of each supernode, nsuper + 1
  const int* Lpi = static_cast<const int*>(L->pi);       // row-index start of each supernode
  const int* Lpx = static_cast<const int*>(L->px);       // value start of each supernode
  const int* Ls = static_cast<const int*>(L->s);         // row indices (the supernode's own columns first)
  std::vector<double> values(L->xsize, 0.0);             // nrow × ncol column-major blocks: L, then Z
  double* Lx = values.data();

  std::vector<int> super_of(sz(n));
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
    }
    for (int q = 1; q < nr; ++q) {
      if (rows[q] <= rows[q - 1]) throw std::runtime_error("selected_inverse: unsorted supernode rows");
    }
  }
  std::vector<int> inverse_perm(sz(n));
  for (int k = 0; k < n; ++k) inverse_perm[sz(perm[k])] = k;
  // Position of entry (r, c), r ≥ c, of P A Pᵀ in the supernodal blocks.
  auto locate = [&](int r, int c) -> long {
    const int K = super_of[sz(c)];
    const int fK = super[K], lK = super[K + 1], nrK = Lpi[K + 1] - Lpi[K];
    int local = r - fK;
    if (r >= lK) {
      const int* rowsK = Ls + Lpi[K];
      const int* at = std::lower_bound(rowsK + (lK - fK), rowsK + nrK, r);
      if (at == rowsK + nrK || *at != r) return -1;
      local = static_cast<int>(at - rowsK);
    }
    return Lpx[K] + local + static_cast<long>(c - fK) * nrK;
  };

  // P A Pᵀ's lower triangle into the blocks.
  for (int j = 0; j < n; ++j) {
    for (int p = Ap[j]; p < Ap[j + 1]; ++p) {
      if (Ai[p] < j) continue;
      const int pi = inverse_perm[sz(Ai[p])], pj = inverse_perm[sz(j)];
      const long at = locate(std::max(pi, pj), std::min(pi, pj));
      if (at < 0) throw std::runtime_error("selected_inverse: an entry of A is not on the factor's pattern");
      Lx[at] += Ax[p];
    }
  }

  // For supernode J with rows R below its columns: runs of R by the ancestor
  // supernode K holding them as columns, and the position of every later row
  // of R within K's rows (the rows of R from K's first column on are rows of
  // K: the pattern's closure). visit(q0, q1, K) sees the run [q0, q1) with
  // pos[p] set for p ∈ [q0, m).
  std::vector<int> pos(sz(max_rows_below));
  auto for_each_ancestor = [&](const int* R, int m, auto&& visit) {
    for (int q0 = 0; q0 < m;) {
      const int K = super_of[sz(R[q0])];
      const int fK = super[K], lK = super[K + 1], nrK = Lpi[K + 1] - Lpi[K];
      const int* rowsK = Ls + Lpi[K];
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
      visit(q0, q1, K);
      q0 = q1;
    }
  };

  // Supernodal Cholesky, right-looking: factor J's diagonal block, solve for
  // the rows below, subtract L_RJ L_RJᵀ from the ancestors (George & Liu 1981,
  // "Computer solution of large sparse positive definite systems", ch. 5; the
  // supernodal form as in CHOLMOD, Chen, Davis, Hager & Rajamanickam 2008,
  // ACM TOMS 35(3):22). Dense kernels: Eigen.
  std::vector<double> buf(sz(max_rows_below) * sz(max_rows_below));
  for (int J = 0; J < nsuper; ++J) {
    const int f = super[J], w = super[J + 1] - f, nr = Lpi[J + 1] - Lpi[J], m = nr - w;
    MatMap blk(Lx + Lpx[J], nr, w, Eigen::OuterStride<>(nr));
    Eigen::Ref<Eigen::MatrixXd, 0, Eigen::OuterStride<>> diag(blk.topRows(w));
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd, 0, Eigen::OuterStride<>>> llt(diag);  // in place, lower triangle
    if (llt.info() != Eigen::Success) {
      throw InputError(where, "a singular or indefinite matrix (a non-positive pivot among the " + std::to_string(w) +
                                  " eliminated at steps " + std::to_string(f) + "–" + std::to_string(f + w - 1) +
                                  " of " + std::to_string(n) + ", the first being row " + std::to_string(perm[f]) + ")",
                       "a symmetric positive definite matrix");
    }
    if (m == 0) continue;
    auto below = blk.bottomRows(m);
    blk.topRows(w).triangularView<Eigen::Lower>().adjoint().solveInPlace<Eigen::OnTheRight>(below);  // L_RJ
    MatMap C(buf.data(), m, m, Eigen::OuterStride<>(m));
    C.triangularView<Eigen::Lower>().setZero();
    C.selfadjointView<Eigen::Lower>().rankUpdate(below);  // L_RJ L_RJᵀ (lower triangle)
    for_each_ancestor(Ls + Lpi[J] + w, m, [&](int q0, int q1, int K) {
      const int fK = super[K], nrK = Lpi[K + 1] - Lpi[K];
      const int* R = Ls + Lpi[J] + w;
      for (int q = q0; q < q1; ++q) {
        double* col = Lx + Lpx[K] + static_cast<long>(R[q] - fK) * nrK;
        for (int p = q; p < m; ++p) col[pos[sz(p)]] -= C(p, q);
      }
    });
  }

  // Pivots against A's diagonal (numerical singularity).
  double min_pivot = INFINITY;
  int min_pivot_row = -1;
  for (int J = 0; J < nsuper; ++J) {
    const int f = super[J], w = super[J + 1] - f, nr = Lpi[J + 1] - Lpi[J];
    for (int q = 0; q < w; ++q) {
      const double d = Lx[Lpx[J] + q + static_cast<long>(q) * nr];
      const double a_jj = diagonal[sz(perm[f + q])];
      const double rel = a_jj > 0.0 ? d * d / a_jj : -1.0;
      if (rel < min_pivot) {
        min_pivot = rel;
        min_pivot_row = perm[f + q];
      }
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
  Eigen::MatrixXd U, ZRJ, tmp;
  for (int J = nsuper - 1; J >= 0; --J) {
    const int f = super[J], w = super[J + 1] - f, nr = Lpi[J + 1] - Lpi[J], m = nr - w;
    MatMap blk(Lx + Lpx[J], nr, w, Eigen::OuterStride<>(nr));
    auto zjj = blk.topRows(w);
    invert_lower(zjj, tmp);  // L_JJ⁻¹
    if (m > 0) U.noalias() = blk.bottomRows(m) * zjj.triangularView<Eigen::Lower>();  // U = L_RJ L_JJ⁻¹
    lower_gram(zjj, tmp);  // L_JJ⁻ᵀ L_JJ⁻¹
    if (m == 0) continue;
    // Gather Z_RR (lower triangle) from the ancestors' final blocks.
    const int* R = Ls + Lpi[J] + w;
    MatMap Y(buf.data(), m, m, Eigen::OuterStride<>(m));
    for_each_ancestor(R, m, [&](int q0, int q1, int K) {
      const int fK = super[K], nrK = Lpi[K + 1] - Lpi[K];
      for (int q = q0; q < q1; ++q) {
        const double* col = Lx + Lpx[K] + static_cast<long>(R[q] - fK) * nrK;
        for (int p = q; p < m; ++p) Y(p, q) = col[pos[sz(p)]];
      }
    });
    ZRJ.noalias() = -(Y.selfadjointView<Eigen::Lower>() * U);
    zjj.triangularView<Eigen::Lower>() -= U.transpose() * ZRJ;  // symmetric: the lower half
    blk.bottomRows(m) = ZRJ;
  }

  // Read Z back onto A's pattern in A's numbering: (A⁻¹)_ij = Z_{π(i), π(j)}.
  for (int j = 0; j < n; ++j) {
    const int pj = inverse_perm[sz(j)];
    for (int p = Ap[j]; p < Ap[j + 1]; ++p) {
      const int pi = inverse_perm[sz(Ai[p])];
      const long at = locate(std::max(pi, pj), std::min(pi, pj));
      if (at < 0) {
        throw std::runtime_error("selected_inverse: entry (" + std::to_string(Ai[p]) + ", " + std::to_string(j) +
                                 ") of A is not on the factor's pattern");
      }
      Ax[p] = Lx[at];
    }
  }

  if (info) {
    info->ordering = order_name;
    info->factor_nonzeros = static_cast<std::int64_t>(L->xsize);
    info->simplicial_nonzeros = static_cast<std::int64_t>(ch.cc.lnz);
    info->factor_flops = ch.cc.fl;
    info->supernodes = nsuper;
    info->largest_front = largest_front;
    info->min_relative_pivot = min_pivot;
  }
  return Z;
}

}  // namespace endo::contact
