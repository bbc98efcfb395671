#include "engine/contact/broad_phase.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Eigenvalues>

#include "engine/error.h"

namespace endo::contact {

namespace {

constexpr int kStackSize = 256;
const char* const kWhere = "build_space_boxes";

size_t sz(int i) { return static_cast<size_t>(i); }

struct Builder {
  const std::vector<anatomy::Vec3>& vertices;
  const std::vector<anatomy::Facet>& facets;
  std::vector<Vec3> centroids;
  SpaceBoxes& out;
  double pad;

  // OBB of facets facet_order[first, first + count): axes from the principal
  // axes of the covariance of their vertices (Gottschalk et al. 1996 use the
  // triangles' area-weighted covariance; the vertex covariance gives the same
  // axes on a regular mesh and is only used to orient a conservative box).
  Obb fit(int first, int count) const {
    Vec3 mean = Vec3::Zero();
    int n = 0;
    for (int i = first; i < first + count; ++i) {
      for (int v : facets[sz(out.facet_order[sz(i)])]) {
        mean += vertices[sz(v)];
        ++n;
      }
    }
    mean /= static_cast<double>(n);
    Mat3 cov = Mat3::Zero();
    for (int i = first; i < first + count; ++i) {
      for (int v : facets[sz(out.facet_order[sz(i)])]) {
        const Vec3 d = vertices[sz(v)] - mean;
        cov += d * d.transpose();
      }
    }
    Eigen::SelfAdjointEigenSolver<Mat3> eig(cov);
    Mat3 axes = eig.eigenvectors();
    // Largest variance first; right-handed.
    axes.col(0).swap(axes.col(2));
    if (axes.determinant() < 0.0) axes.col(2) = -axes.col(2);
    if (!axes.allFinite()) axes = Mat3::Identity();
    Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
    Vec3 hi = -lo;
    for (int i = first; i < first + count; ++i) {
      for (int v : facets[sz(out.facet_order[sz(i)])]) {
        const Vec3 q = axes.transpose() * vertices[sz(v)];
        lo = lo.cwiseMin(q);
        hi = hi.cwiseMax(q);
      }
    }
    Obb box;
    box.axes = axes;
    box.center = axes * (0.5 * (lo + hi));
    box.half_extents = (0.5 * (hi - lo)).array() + pad;
    return box;
  }

  int build(int first, int count, int depth) {
    const int id = static_cast<int>(out.nodes.size());
    out.nodes.emplace_back();
    out.max_depth = std::max(out.max_depth, depth);
    SpaceBoxNode node;
    node.box = fit(first, count);
    node.first = first;
    node.count = count;
    if (count > out.leaf_size) {
      // Split at the median centroid along the box's longest axis.
      int axis = 0;
      node.box.half_extents.maxCoeff(&axis);
      const Vec3 dir = node.box.axes.col(axis);
      auto begin = out.facet_order.begin() + first;
      auto mid = begin + count / 2;
      std::nth_element(begin, mid, begin + count, [&](int a, int b) {
        const double pa = dir.dot(centroids[sz(a)]);
        const double pb = dir.dot(centroids[sz(b)]);
        return pa < pb || (pa == pb && a < b);
      });
      const int left_count = count / 2;
      node.child[0] = build(first, left_count, depth + 1);
      node.child[1] = build(first + left_count, count - left_count, depth + 1);
    }
    out.nodes[sz(id)] = node;
    return id;
  }
};

Vec3 facet_normal_unnormalised(const anatomy::Topology& topo, const std::vector<anatomy::Vec3>& v, int f) {
  const anatomy::Facet& t = topo.facet_vertices[sz(f)];
  return (v[sz(t[1])] - v[sz(t[0])]).cross(v[sz(t[2])] - v[sz(t[0])]);
}

}  // namespace

SpaceBoxes build_space_boxes(const std::vector<anatomy::Vec3>& vertices,
                             const std::vector<anatomy::Facet>& facets,
                             const std::vector<int>& facet_branch, int leaf_size) {
  if (facets.empty()) throw InputError(kWhere, "an empty lumen mesh", "at least one facet");
  if (leaf_size < 1) throw InputError(kWhere, "leaf_size " + std::to_string(leaf_size), "≥ 1");
  if (facet_branch.size() != facets.size()) {
    throw InputError(std::string(kWhere) + ": facet_branch", std::to_string(facet_branch.size()) + " labels",
                     "one per facet (" + std::to_string(facets.size()) + ")");
  }
  const int nv = static_cast<int>(vertices.size());
  for (size_t f = 0; f < facets.size(); ++f) {
    for (int v : facets[f]) {
      if (v < 0 || v >= nv) {
        throw InputError(std::string(kWhere) + ": facet " + std::to_string(f), "vertex index " + std::to_string(v),
                         "an index in [0, " + std::to_string(nv) + ")");
      }
    }
    if (facet_branch[f] < 0) {
      throw InputError(std::string(kWhere) + ": facet_branch[" + std::to_string(f) + "]",
                       "label " + std::to_string(facet_branch[f]), "a label ≥ 0");
    }
  }
  SpaceBoxes out;
  out.leaf_size = leaf_size;
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 hi = -lo;
  for (const anatomy::Facet& f : facets) {
    for (int v : f) {
      lo = lo.cwiseMin(vertices[sz(v)]);
      hi = hi.cwiseMax(vertices[sz(v)]);
    }
  }
  out.scale = (hi - lo).norm();
  if (!(out.scale > 0.0) || !std::isfinite(out.scale)) {
    throw InputError(kWhere, "a lumen of zero or non-finite extent", "a finite surface");
  }
  // Unit normals, as facet_unit_normal (proxy.h) computes them, operation for operation.
  out.facet_normals.resize(facets.size());
  for (size_t f = 0; f < facets.size(); ++f) {
    const anatomy::Facet& t = facets[f];
    const Vec3 n = (vertices[sz(t[1])] - vertices[sz(t[0])]).cross(vertices[sz(t[2])] - vertices[sz(t[0])]);
    const double len = n.norm();
    out.facet_normals[f] = len > 0.0 ? Vec3(n / len) : Vec3::Zero();
  }
  Builder b{vertices, facets, {}, out, 1e-9 * out.scale};
  b.centroids.resize(facets.size());
  for (size_t f = 0; f < facets.size(); ++f) {
    b.centroids[f] = (vertices[sz(facets[f][0])] + vertices[sz(facets[f][1])] + vertices[sz(facets[f][2])]) / 3.0;
  }
  out.branch_labels = facet_branch;
  std::sort(out.branch_labels.begin(), out.branch_labels.end());
  out.branch_labels.erase(std::unique(out.branch_labels.begin(), out.branch_labels.end()), out.branch_labels.end());
  out.facet_order.reserve(facets.size());
  for (int label : out.branch_labels) {
    const int first = static_cast<int>(out.facet_order.size());
    for (size_t f = 0; f < facets.size(); ++f) {
      if (facet_branch[f] == label) out.facet_order.push_back(static_cast<int>(f));
    }
    const int count = static_cast<int>(out.facet_order.size()) - first;
    out.branch_roots.push_back(b.build(first, count, 0));
  }
  return out;
}

SpaceBoxes refit_space_boxes(const SpaceBoxes& boxes, const std::vector<anatomy::Vec3>& vertices,
                             const std::vector<anatomy::Facet>& facets) {
  const char* where = "refit_space_boxes";
  if (facets.size() != boxes.facet_order.size() || facets.size() != boxes.facet_normals.size()) {
    throw InputError(where, std::to_string(facets.size()) + " facets",
                     "the facets the boxes were built on (" + std::to_string(boxes.facet_order.size()) + ")");
  }
  const int nv = static_cast<int>(vertices.size());
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 hi = -lo;
  for (size_t f = 0; f < facets.size(); ++f) {
    for (int v : facets[f]) {
      if (v < 0 || v >= nv) {
        throw InputError(std::string(where) + ": facet " + std::to_string(f), "vertex index " + std::to_string(v),
                         "an index in [0, " + std::to_string(nv) + ")");
      }
      lo = lo.cwiseMin(vertices[sz(v)]);
      hi = hi.cwiseMax(vertices[sz(v)]);
    }
  }
  SpaceBoxes out = boxes;
  out.scale = (hi - lo).norm();
  if (!(out.scale > 0.0) || !std::isfinite(out.scale)) {
    throw InputError(where, "moved vertices of zero or non-finite extent", "a finite surface");
  }
  // Unit normals, as facet_unit_normal (proxy.h) computes them, operation for operation.
  for (size_t f = 0; f < facets.size(); ++f) {
    const anatomy::Facet& t = facets[f];
    const Vec3 n = (vertices[sz(t[1])] - vertices[sz(t[0])]).cross(vertices[sz(t[2])] - vertices[sz(t[0])]);
    const double len = n.norm();
    out.facet_normals[f] = len > 0.0 ? Vec3(n / len) : Vec3::Zero();
  }
  const double pad = 1e-9 * out.scale;
  for (SpaceBoxNode& node : out.nodes) {
    const Mat3& axes = node.box.axes;
    Vec3 blo = Vec3::Constant(std::numeric_limits<double>::infinity());
    Vec3 bhi = -blo;
    for (int i = node.first; i < node.first + node.count; ++i) {
      for (int v : facets[sz(out.facet_order[sz(i)])]) {
        const Vec3 q = axes.transpose() * vertices[sz(v)];
        blo = blo.cwiseMin(q);
        bhi = bhi.cwiseMax(q);
      }
    }
    if (node.count == 0) blo = bhi = Vec3::Zero();
    node.box.center = axes * (0.5 * (blo + bhi));
    node.box.half_extents = (0.5 * (bhi - blo)).array() + pad;
  }
  return out;
}

NearestFacet nearest_facet(const SpaceBoxes& boxes, const anatomy::Topology& topology,
                           const std::vector<anatomy::Vec3>& vertices, const Vec3& p, int hint) {
  NearestFacet best;
  if (!p.allFinite() || boxes.nodes.empty()) return best;
  double best_d2 = std::numeric_limits<double>::infinity();
  if (hint >= 0 && sz(hint) < topology.facet_vertices.size()) {
    const anatomy::Facet& t = topology.facet_vertices[sz(hint)];
    const TriangleClosest c = closest_point_on_triangle(p, vertices[sz(t[0])], vertices[sz(t[1])], vertices[sz(t[2])]);
    best_d2 = (c.point - p).squaredNorm();
    best.facet = hint;
    best.point = c.point;
    best.weights = c.weights;
    best.region = c.region;
  }
  // Each node on the stack with its box distance, computed once when its
  // parent ordered its children (the same values: the pruning and the result
  // are those of recomputing it when the node is popped).
  struct Entry {
    int node;
    double d2;
  };
  Entry stack[kStackSize];
  for (int root : boxes.branch_roots) {
    int top = 0;
    stack[top++] = {root, obb_squared_distance(boxes.nodes[sz(root)].box, p)};
    while (top > 0) {
      const Entry e = stack[--top];
      if (e.d2 >= best_d2) continue;
      const SpaceBoxNode& node = boxes.nodes[sz(e.node)];
      if (node.child[0] < 0) {
        for (int i = node.first; i < node.first + node.count; ++i) {
          const int f = boxes.facet_order[sz(i)];
          const anatomy::Facet& t = topology.facet_vertices[sz(f)];
          const TriangleClosest c =
              closest_point_on_triangle(p, vertices[sz(t[0])], vertices[sz(t[1])], vertices[sz(t[2])]);
          const double d2 = (c.point - p).squaredNorm();
          if (d2 < best_d2) {
            best_d2 = d2;
            best.facet = f;
            best.point = c.point;
            best.weights = c.weights;
            best.region = c.region;
          }
        }
        continue;
      }
      if (top + 2 > kStackSize) return NearestFacet{};
      // Visit the nearer child first (pushed last).
      const SpaceBoxNode& a = boxes.nodes[sz(node.child[0])];
      const SpaceBoxNode& b = boxes.nodes[sz(node.child[1])];
      const double da = obb_squared_distance(a.box, p);
      const double db = obb_squared_distance(b.box, p);
      if (da <= db) {
        stack[top++] = {node.child[1], db};
        stack[top++] = {node.child[0], da};
      } else {
        stack[top++] = {node.child[0], da};
        stack[top++] = {node.child[1], db};
      }
    }
  }
  if (best.facet < 0) return best;
  best.distance = std::sqrt(best_d2);
  best.ok = true;
  return best;
}

SegmentHit first_entering_crossing(const SpaceBoxes& boxes, const anatomy::Topology& topology,
                                   const std::vector<anatomy::Vec3>& vertices, const Vec3& s0,
                                   const Vec3& s1, std::span<const int> skip) {
  SegmentHit hit;
  if (!s0.allFinite() || !s1.allFinite()) {
    hit.ok = false;
    return hit;
  }
  const Vec3 d = s1 - s0;
  double best_t = std::numeric_limits<double>::infinity();
  Vec3 end = s1;  // shrinks to the best hit so far
  int stack[kStackSize];
  for (int root : boxes.branch_roots) {
    int top = 0;
    stack[top++] = root;
    while (top > 0) {
      const SpaceBoxNode& node = boxes.nodes[sz(stack[--top])];
      if (!obb_segment_overlap(node.box, s0, end)) continue;
      if (node.child[0] < 0) {
        for (int i = node.first; i < node.first + node.count; ++i) {
          const int f = boxes.facet_order[sz(i)];
          const anatomy::Facet& tri = topology.facet_vertices[sz(f)];
          if (!(facet_normal_unnormalised(topology, vertices, f).dot(d) > 0.0)) continue;  // not entering
          if (std::find(skip.begin(), skip.end(), f) != skip.end()) continue;
          double t = 0.0;
          std::array<double, 3> w{};
          if (!segment_triangle(s0, s1, vertices[sz(tri[0])], vertices[sz(tri[1])], vertices[sz(tri[2])], 1e-9, &t,
                                &w)) {
            continue;
          }
          if (t < best_t || (t == best_t && f < hit.facet)) {
            best_t = t;
            hit.facet = f;
            hit.t = t;
            // Clamp the weights into the triangle so the point lies on the facet.
            double sum = 0.0;
            for (double& x : w) {
              x = std::max(x, 0.0);
              sum += x;
            }
            for (double& x : w) x /= sum;
            hit.weights = w;
            hit.point = w[0] * vertices[sz(tri[0])] + w[1] * vertices[sz(tri[1])] + w[2] * vertices[sz(tri[2])];
            end = s0 + std::min(1.0, t * (1.0 + 1e-12) + 1e-15) * d;
          }
        }
        continue;
      }
      if (top + 2 > kStackSize) {
        hit.ok = false;
        return hit;
      }
      stack[top++] = node.child[1];
      stack[top++] = node.child[0];
    }
  }
  return hit;
}

void facets_in_box(const SpaceBoxes& boxes, const Obb& query, std::vector<int>& out) {
  out.clear();
  std::vector<int> stack;
  for (int root : boxes.branch_roots) {
    stack.push_back(root);
    while (!stack.empty()) {
      const SpaceBoxNode& node = boxes.nodes[sz(stack.back())];
      stack.pop_back();
      if (!obb_overlap(node.box, query)) continue;
      if (node.child[0] < 0) {
        for (int i = node.first; i < node.first + node.count; ++i) out.push_back(boxes.facet_order[sz(i)]);
      } else {
        stack.push_back(node.child[1]);
        stack.push_back(node.child[0]);
      }
    }
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
}

}  // namespace endo::contact
