#include "engine/anatomy/marching_cubes.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/LU>

#include "engine/error.h"

namespace endo::anatomy {

namespace {

// Edge parameter clamp (see the header): keeps every vertex at least 1 % of an
// edge away from the grid nodes, so facets around a node whose value equals the
// iso value keep a non-zero area (≥ ~0.87·10⁻⁴ voxel² for a corner cut).
constexpr double kEdgeClampT = 0.01;

// Cube corner c ∈ [0, 8) sits at offset (c & 1, (c >> 1) & 1, (c >> 2) & 1).
// Edge e ∈ [0, 12): axis = e / 4 (x, y, z); o = e % 4 gives the offsets (o & 1, o >> 1)
// along the two other axes in increasing order ((y, z) for x-edges, (x, z) for
// y-edges, (x, y) for z-edges).
constexpr std::array<std::array<int, 2>, 12> kEdgeCorners = {{{0, 1}, {2, 3}, {4, 5}, {6, 7},
                                                              {0, 2}, {1, 3}, {4, 6}, {5, 7},
                                                              {0, 4}, {1, 5}, {2, 6}, {3, 7}}};

// Faces −x, +x, −y, +y, −z, +z; corners counter-clockwise seen from outside the
// cube (outward normal by the right-hand rule).
constexpr std::array<std::array<int, 4>, 6> kFaceCorners = {
    {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}}};

constexpr int edge_between(int c0, int c1) {
  for (int e = 0; e < 12; ++e) {
    const auto& ec = kEdgeCorners[static_cast<size_t>(e)];
    if ((ec[0] == c0 && ec[1] == c1) || (ec[0] == c1 && ec[1] == c0)) return e;
  }
  return -1;
}

// Face f's side a runs from corner a to corner a + 1 (cyclically).
constexpr std::array<std::array<int, 4>, 6> make_face_edges() {
  std::array<std::array<int, 4>, 6> out{};
  for (size_t f = 0; f < 6; ++f) {
    for (size_t a = 0; a < 4; ++a) out[f][a] = edge_between(kFaceCorners[f][a], kFaceCorners[f][(a + 1) % 4]);
  }
  return out;
}
constexpr auto kFaceEdges = make_face_edges();

// Bit f set when edge e lies on face f.
constexpr std::array<std::uint8_t, 12> make_edge_faces() {
  std::array<std::uint8_t, 12> out{};
  for (size_t f = 0; f < 6; ++f) {
    for (size_t a = 0; a < 4; ++a) out[static_cast<size_t>(kFaceEdges[f][a])] |= static_cast<std::uint8_t>(1u << f);
  }
  return out;
}
constexpr auto kEdgeFaces = make_edge_faces();

// Extent of the inside voxels of one image row: first and last inside index, or -1.
// Scans in chunks whose "any inside" test the compiler can vectorise, since most
// rows of a vessel volume hold no inside voxel at all.
template <class T, class Inside>
void row_extent(const T* row, int n, const Inside& inside, int& first, int& last) {
  first = -1;
  last = -1;
  constexpr int kChunk = 32;
  int i = 0;
  for (; i + kChunk <= n; i += kChunk) {
    int any = 0;
    for (int m = 0; m < kChunk; ++m) any |= static_cast<int>(inside(row[i + m]));
    if (any != 0) break;
  }
  for (; i < n; ++i) {
    if (inside(row[i])) {
      first = i;
      break;
    }
  }
  if (first < 0) return;
  for (int b = n - 1; b >= first; --b) {
    if (inside(row[b])) {
      last = b;
      break;
    }
  }
}

void validate(const ImageGeometry& g, std::size_t voxel_count, const char* what) {
  const std::string where = std::string("marching_cubes: ") + what;
  if (g.size[0] < 0 || g.size[1] < 0 || g.size[2] < 0) {
    throw InputError(where + " geometry.size",
                     "size (" + std::to_string(g.size[0]) + ", " + std::to_string(g.size[1]) + ", " +
                         std::to_string(g.size[2]) + ")",
                     "non-negative sizes");
  }
  if (voxel_count != g.voxel_count()) {
    throw InputError(where + " voxels", std::to_string(voxel_count) + " values",
                     std::to_string(g.voxel_count()) + " (= size[0]·size[1]·size[2])");
  }
  if (!(g.spacing.minCoeff() > 0.0) || !g.spacing.allFinite()) {
    throw InputError(where + " geometry.spacing", "a non-positive or non-finite spacing", "spacing > 0");
  }
  const double det = g.direction.determinant();
  if (!std::isfinite(det) || std::abs(det) < 1e-6) {
    throw InputError(where + " geometry.direction", "determinant " + std::to_string(det),
                     "an invertible direction matrix (|det| = 1 for a rotation or reflection)");
  }
}

// The extraction, for any voxel type: rel(v) is the value relative to the iso
// value (> 0 inside), inside(v) the classification, which must agree with rel.
template <class T, class Rel, class Inside>
TriangleMesh extract(const Image<T>& image, const Rel& rel, const Inside& inside) {
  const ImageGeometry& g = image.geometry;
  TriangleMesh mesh;
  const int nx = g.size[0];
  const int ny = g.size[1];
  const int nz = g.size[2];
  if (nx == 0 || ny == 0 || nz == 0) return mesh;

  const Eigen::Matrix3d to_physical = g.direction * g.spacing.asDiagonal();
  // A reflection turns the index-space winding inside out (det < 0): swap it back.
  const bool flip = to_physical.determinant() < 0.0;

  // Stage 1: inside extent of every row (j, k).
  std::vector<int> row_first(static_cast<size_t>(ny) * static_cast<size_t>(nz));
  std::vector<int> row_last(row_first.size());
  for (int k = 0; k < nz; ++k) {
    for (int j = 0; j < ny; ++j) {
      const size_t r = static_cast<size_t>(j) + static_cast<size_t>(ny) * static_cast<size_t>(k);
      row_extent(&image.voxels[g.linear_index(0, j, k)], nx, inside, row_first[r], row_last[r]);
    }
  }

  // Stage 2: cubes (i, j, k) with corners (i..i+1, j..j+1, k..k+1), over the
  // padded range i ∈ [-1, nx-1] etc. Edge → vertex caches: x- and y-edges of two
  // planes of nodes (z-levels k and k+1), z-edges of the current layer; indexed by
  // the edge's lower node (i+1) + stride·(j+1). An entry is valid when ≥ the vertex
  // count at the time its plane was first touched (no clearing between layers).
  const int stride = nx + 2;
  const size_t plane_size = static_cast<size_t>(stride) * static_cast<size_t>(ny + 2);
  std::array<std::vector<int>, 2> cache_x{std::vector<int>(plane_size, -1), std::vector<int>(plane_size, -1)};
  std::array<std::vector<int>, 2> cache_y{std::vector<int>(plane_size, -1), std::vector<int>(plane_size, -1)};
  std::vector<int> cache_z(plane_size, -1);
  std::array<int, 2> plane_base{0, 0};
  int z_base = 0;

  auto add_facet = [&](int a, int b, int c) {
    if (flip) {
      mesh.facets.push_back({a, c, b});
    } else {
      mesh.facets.push_back({a, b, c});
    }
  };

  for (int k = -1; k < nz; ++k) {
    const size_t bottom = static_cast<size_t>((k + 1) & 1);  // plane of z-level k
    const size_t top = static_cast<size_t>((k + 2) & 1);     // plane of z-level k + 1
    plane_base[top] = static_cast<int>(mesh.vertices.size());
    z_base = static_cast<int>(mesh.vertices.size());

    for (int j = -1; j < ny; ++j) {
      // The four node rows (j + y, k + z), q = y + 2z; nullptr for padding rows.
      std::array<const T*, 4> rows{};
      int lo = std::numeric_limits<int>::max();
      int hi = -1;
      for (int q = 0; q < 4; ++q) {
        const int jj = j + (q & 1);
        const int kk = k + (q >> 1);
        if (jj < 0 || jj >= ny || kk < 0 || kk >= nz) continue;
        rows[static_cast<size_t>(q)] = &image.voxels[g.linear_index(0, jj, kk)];
        const size_t r = static_cast<size_t>(jj) + static_cast<size_t>(ny) * static_cast<size_t>(kk);
        if (row_first[r] >= 0) {
          lo = std::min(lo, row_first[r]);
          hi = std::max(hi, row_last[r]);
        }
      }
      if (hi < 0) continue;  // all four rows outside: no cube of this row is crossed
      const int i_begin = std::max(lo - 1, -1);
      const int i_end = std::min(hi, nx - 1);

      // Node column at x index ii: relative values, inside flags, real (not padding).
      struct Column {
        std::array<double, 4> value;
        int bits;   // bit q set when node q is inside
        int real;   // bit q set when node q is a voxel of the image
      };
      auto column = [&](int ii) {
        Column c{{-1.0, -1.0, -1.0, -1.0}, 0, 0};
        if (ii < 0 || ii >= nx) return c;
        for (int q = 0; q < 4; ++q) {
          const T* row = rows[static_cast<size_t>(q)];
          if (row == nullptr) continue;
          const T v = row[ii];
          c.value[static_cast<size_t>(q)] = rel(v);
          c.bits |= static_cast<int>(inside(v)) << q;
          c.real |= 1 << q;
        }
        return c;
      };

      Column left = column(i_begin);
      for (int i = i_begin; i <= i_end; ++i) {
        const Column right = column(i + 1);
        // Corner c = x + 2q with q = c >> 1: interleave the two columns' bits.
        int code = 0;
        for (int q = 0; q < 4; ++q) {
          code |= ((left.bits >> q) & 1) << (2 * q);
          code |= ((right.bits >> q) & 1) << (2 * q + 1);
        }
        if (code == 0 || code == 0xFF) {
          left = right;
          continue;
        }
        const Column* cols[2] = {&left, &right};
        auto corner_value = [&](int c) { return cols[c & 1]->value[static_cast<size_t>(c >> 1)]; };
        auto corner_real = [&](int c) { return ((cols[c & 1]->real >> (c >> 1)) & 1) != 0; };
        auto corner_inside = [&](int c) { return ((code >> c) & 1) != 0; };

        // Directed iso-segments on the six faces: on a face seen from outside the
        // cube with its corners counter-clockwise, a segment runs from the side
        // where the walk enters the inside to the side where it leaves, so the
        // inside lies on its right and the loops below wind outward.
        std::array<int, 12> next;
        next.fill(-1);
        for (size_t f = 0; f < 6; ++f) {
          const auto& fc = kFaceCorners[f];
          const auto& fe = kFaceEdges[f];
          std::array<bool, 4> b{};
          for (size_t a = 0; a < 4; ++a) b[a] = corner_inside(fc[a]);
          int enters[2] = {-1, -1};
          int exit_side = -1;
          int n_enter = 0;
          for (int a = 0; a < 4; ++a) {
            const bool here = b[static_cast<size_t>(a)];
            const bool there = b[static_cast<size_t>((a + 1) & 3)];
            if (!here && there) enters[n_enter++] = a;
            if (here && !there) exit_side = a;
          }
          if (n_enter == 1) {
            next[static_cast<size_t>(fe[static_cast<size_t>(enters[0])])] = fe[static_cast<size_t>(exit_side)];
          } else if (n_enter == 2) {
            // Ambiguous face (inside corners on a diagonal): asymptotic decider
            // (Nielson & Hamann 1991). The saddle value has the sign of
            // v_in·v_in' − v_out·v_out' (its denominator is positive here); the
            // products are formed identically by both cubes sharing the face.
            const int in0 = b[0] ? 0 : 1;
            const double p_in = corner_value(fc[static_cast<size_t>(in0)]) * corner_value(fc[static_cast<size_t>(in0 + 2)]);
            const double p_out =
                corner_value(fc[static_cast<size_t>(1 - in0)]) * corner_value(fc[static_cast<size_t>(3 - in0)]);
            const bool inside_connected = p_in > p_out;
            for (int s = 0; s < 2; ++s) {
              const int a = enters[s];
              // Connected inside corners: each outside corner is cut off alone, the
              // segment entering at side a leaves at side a − 1; otherwise each
              // inside corner is cut off alone and it leaves at side a + 1.
              const int partner = inside_connected ? ((a + 3) & 3) : ((a + 1) & 3);
              next[static_cast<size_t>(fe[static_cast<size_t>(a)])] = fe[static_cast<size_t>(partner)];
            }
          }
        }

        // Vertex of cube edge e, created once per grid edge.
        auto edge_vertex = [&](int e) {
          const int axis = e >> 2;
          const int u = e & 1;
          const int w = (e >> 1) & 1;
          int* slot = nullptr;
          int base = 0;
          if (axis == 0) {
            const size_t pl = w == 0 ? bottom : top;
            slot = &cache_x[pl][static_cast<size_t>(i + 1) + static_cast<size_t>(stride) * static_cast<size_t>(j + u + 1)];
            base = plane_base[pl];
          } else if (axis == 1) {
            const size_t pl = w == 0 ? bottom : top;
            slot = &cache_y[pl][static_cast<size_t>(i + u + 1) + static_cast<size_t>(stride) * static_cast<size_t>(j + 1)];
            base = plane_base[pl];
          } else {
            slot = &cache_z[static_cast<size_t>(i + u + 1) + static_cast<size_t>(stride) * static_cast<size_t>(j + w + 1)];
            base = z_base;
          }
          if (*slot >= base) return *slot;
          const int c0 = kEdgeCorners[static_cast<size_t>(e)][0];
          const int c1 = kEdgeCorners[static_cast<size_t>(e)][1];
          double t = 0.5;  // an edge to a padding node: half a voxel out
          if (corner_real(c0) && corner_real(c1)) {
            const double v0 = corner_value(c0);
            const double v1 = corner_value(c1);
            t = v0 / (v0 - v1);  // linear interpolation of the zero crossing
            if (!(t >= kEdgeClampT)) t = kEdgeClampT;  // also catches NaN
            if (t > 1.0 - kEdgeClampT) t = 1.0 - kEdgeClampT;
          }
          Eigen::Vector3d ijk(i + (c0 & 1), j + ((c0 >> 1) & 1), k + ((c0 >> 2) & 1));
          ijk[axis] += t;
          *slot = static_cast<int>(mesh.vertices.size());
          mesh.vertices.emplace_back(g.origin + to_physical * ijk);
          return *slot;
        };

        // Chain the segments into closed loops and triangulate each as a disk.
        int visited = 0;
        for (int e0 = 0; e0 < 12; ++e0) {
          if (next[static_cast<size_t>(e0)] < 0 || ((visited >> e0) & 1) != 0) continue;
          std::array<int, 12> loop_edges{};
          std::array<int, 12> loop{};
          int n = 0;
          for (int e = e0; ((visited >> e) & 1) == 0; e = next[static_cast<size_t>(e)]) {
            visited |= 1 << e;
            loop_edges[static_cast<size_t>(n)] = e;
            loop[static_cast<size_t>(n)] = edge_vertex(e);
            ++n;
          }
          if (n == 3) {
            add_facet(loop[0], loop[1], loop[2]);
          } else if (n == 4) {
            // Split along a diagonal whose ends do not share a cube face: such a
            // diagonal is interior to this cube and cannot be produced by the
            // neighbour across that face (at least one of the two always qualifies).
            const bool ok02 = (kEdgeFaces[static_cast<size_t>(loop_edges[0])] & kEdgeFaces[static_cast<size_t>(loop_edges[2])]) == 0;
            const bool ok13 = (kEdgeFaces[static_cast<size_t>(loop_edges[1])] & kEdgeFaces[static_cast<size_t>(loop_edges[3])]) == 0;
            bool use02 = ok02;
            if (ok02 && ok13) {
              const auto& p = mesh.vertices;
              const double d02 = (p[static_cast<size_t>(loop[0])] - p[static_cast<size_t>(loop[2])]).squaredNorm();
              const double d13 = (p[static_cast<size_t>(loop[1])] - p[static_cast<size_t>(loop[3])]).squaredNorm();
              use02 = d02 <= d13;
            }
            if (use02) {
              add_facet(loop[0], loop[1], loop[2]);
              add_facet(loop[0], loop[2], loop[3]);
            } else {
              add_facet(loop[1], loop[2], loop[3]);
              add_facet(loop[1], loop[3], loop[0]);
            }
          } else {
            Vec3 centroid = Vec3::Zero();
            for (int m = 0; m < n; ++m) centroid += mesh.vertices[static_cast<size_t>(loop[static_cast<size_t>(m)])];
            centroid /= static_cast<double>(n);
            const int c = static_cast<int>(mesh.vertices.size());
            mesh.vertices.push_back(centroid);
            for (int m = 0; m < n; ++m) add_facet(c, loop[static_cast<size_t>(m)], loop[static_cast<size_t>((m + 1) % n)]);
          }
        }
        left = right;
      }
    }
  }
  return mesh;
}

}  // namespace

double face_saddle_value(double v00, double v10, double v01, double v11) {
  // Nielson & Hamann 1991: B(s,t) = v00(1−s)(1−t) + v10 s(1−t) + v01(1−s)t + v11 st has
  // its saddle at s* = (v00 − v01)/D, t* = (v00 − v10)/D with D = v00 + v11 − v10 − v01,
  // where B = (v00·v11 − v10·v01)/D.
  const double denom = v00 + v11 - v10 - v01;
  if (denom == 0.0) return std::numeric_limits<double>::quiet_NaN();
  return (v00 * v11 - v10 * v01) / denom;
}

TriangleMesh marching_cubes(const Image<float>& field, float iso) {
  validate(field.geometry, field.voxels.size(), "field");
  if (!std::isfinite(iso)) {
    throw InputError("marching_cubes: iso", "iso value " + std::to_string(iso), "a finite value");
  }
  const double iso_d = iso;
  return extract(
      field, [iso_d](float v) { return static_cast<double>(v) - iso_d; }, [iso](float v) { return v > iso; });
}

TriangleMesh marching_cubes(const Mask& mask) {
  validate(mask.geometry, mask.voxels.size(), "mask");
  // Values 1 (inside) and 0 relative to iso 0.5.
  return extract(
      mask, [](std::uint8_t v) { return v != 0 ? 0.5 : -0.5; }, [](std::uint8_t v) { return v != 0; });
}

}  // namespace endo::anatomy
