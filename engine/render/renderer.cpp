// The GL passes of the fluoroscopy and the 3D view (see render.h for the model).
#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <algorithm>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <string>
#include <thread>

#include <Eigen/Geometry>

#include "engine/error.h"
#include "engine/render/render.h"

namespace endo::render {

namespace {

constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------
// Shaders (GLSL 4.50 core).

const char* kFluoroMeshVs = R"(#version 450 core
layout(location = 0) in vec3 position;
uniform mat4 mvp;
out vec3 world;
void main() { world = position; gl_Position = mvp * vec4(position, 1.0); })";

// Signed distance pass: +|P−S| where the ray leaves the lumen, −|P−S| where it
// enters; additive blending sums the chord length inside the lumen.
const char* kThicknessFs = R"(#version 450 core
in vec3 world;
uniform vec3 source;
uniform float offset;
layout(location = 0) out float value;
void main() {
  float dist = length(world - source) - offset;
  value = gl_FrontFacing ? -dist : dist;
})";

const char* kWireVs = R"(#version 450 core
layout(location = 0) in vec2 pixel;
layout(location = 1) in vec2 local;
layout(location = 2) in float amplitude;
uniform vec2 size;
out vec2 v_local;
out float v_amplitude;
void main() {
  v_local = local; v_amplitude = amplitude;
  gl_Position = vec4((pixel.x + 0.5) * 2.0 / size.x - 1.0, 1.0 - (pixel.y + 0.5) * 2.0 / size.y, 0.0, 1.0);
})";

// Cylinder profile: line integral 2 μ √(r² − s²) = amplitude √(1 − ρ²).
const char* kWireFs = R"(#version 450 core
in vec2 v_local;
in float v_amplitude;
layout(location = 0) out float value;
void main() {
  float rho2 = dot(v_local, v_local);
  if (rho2 > 1.0) discard;
  value = v_amplitude * sqrt(1.0 - rho2);
})";

const char* kFullscreenVs = R"(#version 450 core
void main() {
  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
})";

const char* kCompositeFs = R"(#version 450 core
uniform sampler2D background;   // L_ct, uploaded with row 0 = top
uniform sampler2D thickness;    // t_vessel, GL rows
uniform sampler2D wire;         // L_wire, GL rows
uniform float contrast_mu;      // level * mu_contrast (0 without contrast)
uniform float photons;          // N0; 0: no noise
uniform uvec2 seed;
uniform vec2 window;            // lo, hi
uniform int height;
layout(location = 0) out vec4 color;
uint pcg(uint v) {  // PCG-RXS-M-XS 32-bit hash (O'Neill 2014; Jarzynski & Olano, JCGT 2020)
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}
void main() {
  // The target is stored top row first (read back without a flip): its row
  // gl_FragCoord.y is image row top_row; the wire and vessel layers are in GL
  // rows (bottom-up).
  ivec2 frag_px = ivec2(gl_FragCoord.xy);
  int top_row = frag_px.y;
  // texture() at the texel centres with NEAREST filtering reads exactly the
  // texel; on llvmpipe it costs about half of texelFetch.
  vec2 uv = (vec2(float(frag_px.x), float(height - 1 - top_row)) + 0.5) / vec2(textureSize(wire, 0));
  float L = texture(background, vec2(uv.x, (float(top_row) + 0.5) / float(height))).r
          + texture(wire, uv).r;
  if (contrast_mu > 0.0) L += contrast_mu * max(texture(thickness, uv).r, 0.0);
  if (photons > 0.0) {
    uint h1 = pcg(uint(frag_px.x) ^ pcg(uint(top_row) ^ seed.x));
    uint h2 = pcg(h1 ^ seed.y);
    float u1 = (float(h1 >> 8) + 0.5) / 16777216.0;
    float u2 = (float(h2 >> 8) + 0.5) / 16777216.0;
    float g = sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);  // Box–Muller 1958
    float mean = photons * exp(-L);
    float n = max(mean + sqrt(mean) * g, 0.5);  // Gaussian limit of Poisson counts
    L = -log(n / photons);
  }
  float grey = clamp((window.y - L) / (window.y - window.x), 0.0, 1.0);
  color = vec4(grey, grey, grey, 1.0);
})";

// Two-sided Lambert + Blinn–Phong headlight (Blinn 1977), evaluated per vertex
// (Gouraud 1971): the lumen's triangles are 1–2 pixels at the usual zoom, so
// per-fragment lighting would look the same and cost a normalisation and a pow
// per fragment on llvmpipe.
const char* kLitVs = R"(#version 450 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec4 color;
uniform mat4 mvp;
uniform vec3 eye;
uniform float alpha_scale;
out vec4 v_color;
void main() {
  vec3 n = normalize(normal);
  vec3 l = normalize(eye - position);
  float diffuse = abs(dot(n, l));
  float spec = pow(diffuse, 40.0) * 0.25;
  v_color = vec4(color.rgb * (0.3 + 0.7 * diffuse) + vec3(spec), color.a * alpha_scale);
  gl_Position = mvp * vec4(position, 1.0);
})";

const char* kLitFs = R"(#version 450 core
in vec4 v_color;
layout(location = 0) out vec4 color;
void main() { color = v_color; })";

GLuint compile(GLenum type, const char* source) {
  GLuint s = glCreateShader(type);
  glShaderSource(s, 1, &source, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetShaderInfoLog(s, sizeof log, nullptr, log);
    glDeleteShader(s);
    throw RenderError(std::string("glCompileShader: ") + log);
  }
  return s;
}

GLuint link(const char* vs, const char* fs) {
  GLuint v = compile(GL_VERTEX_SHADER, vs), f = compile(GL_FRAGMENT_SHADER, fs);
  GLuint p = glCreateProgram();
  glAttachShader(p, v);
  glAttachShader(p, f);
  glLinkProgram(p);
  glDeleteShader(v);
  glDeleteShader(f);
  GLint ok = 0;
  glGetProgramiv(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetProgramInfoLog(p, sizeof log, nullptr, log);
    glDeleteProgram(p);
    throw RenderError(std::string("glLinkProgram: ") + log);
  }
  return p;
}

GLint uniform(GLuint program, const char* name) { return glGetUniformLocation(program, name); }

void set_mat4(GLuint program, const char* name, const Eigen::Matrix4d& m) {
  const Eigen::Matrix4f f = m.cast<float>();
  glUniformMatrix4fv(uniform(program, name), 1, GL_FALSE, f.data());  // Eigen is column-major
}

// Colour target (+ optional depth) of one size.
struct Target {
  GLuint fbo = 0, tex = 0, depth = 0;
  int w = 0, h = 0;
  void release() {
    if (fbo) glDeleteFramebuffers(1, &fbo);
    if (tex) glDeleteTextures(1, &tex);
    if (depth) glDeleteRenderbuffers(1, &depth);
    fbo = tex = depth = 0;
    w = h = 0;
  }
  void ensure(int width, int height, GLenum internal_format, bool with_depth) {
    if (fbo && w == width && h == height) return;
    release();
    w = width;
    h = height;
    glCreateTextures(GL_TEXTURE_2D, 1, &tex);
    glTextureStorage2D(tex, 1, internal_format, w, h);
    glTextureParameteri(tex, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    glTextureParameteri(tex, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    glCreateFramebuffers(1, &fbo);
    glNamedFramebufferTexture(fbo, GL_COLOR_ATTACHMENT0, tex, 0);
    if (with_depth) {
      glCreateRenderbuffers(1, &depth);
      glNamedRenderbufferStorage(depth, GL_DEPTH_COMPONENT24, w, h);
      glNamedFramebufferRenderbuffer(fbo, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, depth);
    }
    if (glCheckNamedFramebufferStatus(fbo, GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE)
      throw RenderError("glCheckNamedFramebufferStatus: framebuffer " + std::to_string(w) + "x" + std::to_string(h) +
                        " incomplete");
  }
};

// Reads the bound framebuffer's RGBA8 colour. Both views draw their colour
// target upside down (framebuffer row r holds image row r: the composite
// addresses its rows that way, the 3D view's clip y is negated), so
// glReadPixels' rows, first row first, are the frame's, row 0 at the top: no
// flip (which cost a third of the read-back: 0.44 of 0.75 ms at 640 × 480).
Frame read_rgba_top_down(int w, int h) {
  Frame f;
  f.width = w;
  f.height = h;
  f.rgba.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h) * 4);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, w, h, GL_RGBA, GL_UNSIGNED_BYTE, f.rgba.data());
  return f;
}

std::uint64_t splitmix64(std::uint64_t x) {  // Steele, Lea & Flood 2014 (SplitMix64 finaliser)
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// Fluoroscopy clip matrix from the C-arm (carm.h): clip = (k_u p·u, −k_v p·v, A z + B, z),
// p = P − S, z = p·d; k = SDD / (detector half size); the row flip puts image row 0 at the top.
Eigen::Matrix4d fluoro_matrix(const CArm& c, double near, double far) {
  const CArmAxes a = carm_axes(c.primary_rad, c.secondary_rad);
  const Vec3 S = carm_source(c);
  const double ku = c.source_to_detector_m / (0.5 * c.detector_width_m);
  const double kv = c.source_to_detector_m / (0.5 * c.detector_height_m);
  const double A = (far + near) / (far - near), B = -2.0 * far * near / (far - near);
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m.block<1, 3>(0, 0) = ku * a.u.transpose();
  m(0, 3) = -ku * a.u.dot(S);
  m.block<1, 3>(1, 0) = -kv * a.v.transpose();
  m(1, 3) = kv * a.v.dot(S);
  m.block<1, 3>(3, 0) = a.d.transpose();
  m(3, 3) = -a.d.dot(S);
  m.row(2) = A * m.row(3);
  m(2, 3) += B;
  return m;
}

// Standard look-at and perspective (the gluLookAt / gluPerspective matrices).
Eigen::Matrix4d look_at(const Vec3& eye, const Vec3& center, Vec3 up) {
  const Vec3 f = (center - eye).normalized();
  if (std::abs(f.dot(up.normalized())) > 0.999) up = Vec3(0, 1, 0);
  const Vec3 s = f.cross(up).normalized();
  const Vec3 u = s.cross(f);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<1, 3>(0, 0) = s.transpose();
  m.block<1, 3>(1, 0) = u.transpose();
  m.block<1, 3>(2, 0) = -f.transpose();
  m(0, 3) = -s.dot(eye);
  m(1, 3) = -u.dot(eye);
  m(2, 3) = f.dot(eye);
  return m;
}

Eigen::Matrix4d perspective(double fov_y, double aspect, double near, double far) {
  const double f = 1.0 / std::tan(0.5 * fov_y);
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 0) = f / aspect;
  m(1, 1) = f;
  m(2, 2) = (far + near) / (near - far);
  m(2, 3) = 2.0 * far * near / (near - far);
  m(3, 2) = -1.0;
  return m;
}

std::array<float, 3> grade_color(anatomy::Grade g) {
  switch (g) {
    case anatomy::Grade::Safe: return {0.20f, 0.85f, 0.30f};
    case anatomy::Grade::Warning: return {1.00f, 0.80f, 0.10f};
    case anatomy::Grade::Dangerous: return {0.95f, 0.20f, 0.15f};
    case anatomy::Grade::Outside: return {0.85f, 0.25f, 0.90f};
  }
  return {0.8f, 0.8f, 0.8f};
}

constexpr std::array<float, 3> kWallColor{0.72f, 0.76f, 0.84f};

// Uniform grid of the lumen vertices (cell lists in CSR form) for the grade halo.
struct VertexGrid {
  Vec3 origin = Vec3::Zero();
  double cell = 4e-3;
  std::array<int, 3> dims{1, 1, 1};
  std::vector<int> begin, ids;
  std::array<int, 3> cell_of(const Vec3& p) const {
    std::array<int, 3> c{};
    for (int a = 0; a < 3; ++a)
      c[static_cast<std::size_t>(a)] = std::clamp(static_cast<int>(std::floor((p[a] - origin[a]) / cell)), 0,
                                                  dims[static_cast<std::size_t>(a)] - 1);
    return c;
  }
  int index(int i, int j, int k) const { return i + dims[0] * (j + dims[1] * k); }
  void build(const std::vector<Vec3>& v) {
    const auto b = anatomy::bounds(anatomy::TriangleMesh{v, {}});
    origin = b[0];
    for (int a = 0; a < 3; ++a)
      dims[static_cast<std::size_t>(a)] = std::max(1, static_cast<int>((b[1][a] - b[0][a]) / cell) + 1);
    begin.assign(static_cast<std::size_t>(dims[0]) * dims[1] * dims[2] + 1, 0);
    std::vector<int> cell_id(v.size());
    for (std::size_t i = 0; i < v.size(); ++i) {
      const auto c = cell_of(v[i]);
      cell_id[i] = index(c[0], c[1], c[2]);
      ++begin[static_cast<std::size_t>(cell_id[i]) + 1];
    }
    for (std::size_t i = 1; i < begin.size(); ++i) begin[i] += begin[i - 1];
    ids.resize(v.size());
    std::vector<int> fill(begin.begin(), begin.end() - 1);
    for (std::size_t i = 0; i < v.size(); ++i) ids[static_cast<std::size_t>(fill[static_cast<std::size_t>(cell_id[i])]++)] = static_cast<int>(i);
  }
};

// Interleaved lit vertices: position, normal, RGBA.
struct LitMesh {
  std::vector<float> data;
  void vertex(const Vec3& p, const Vec3& n, const std::array<float, 3>& c, float alpha = 1.0f) {
    data.insert(data.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()),
                             static_cast<float>(n.x()), static_cast<float>(n.y()), static_cast<float>(n.z()), c[0],
                             c[1], c[2], alpha});
  }
  std::size_t count() const { return data.size() / 10; }
};

Vec3 any_perpendicular(const Vec3& t) {
  const Vec3 a = std::abs(t.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  return t.cross(a).normalized();
}

void add_sphere(LitMesh& m, const Vec3& c, double r, const std::array<float, 3>& col) {
  constexpr int kLat = 8, kLon = 12;
  auto point = [&](int i, int j) {
    const double th = kPi * i / kLat, ph = 2.0 * kPi * j / kLon;
    return Vec3(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
  };
  for (int i = 0; i < kLat; ++i)
    for (int j = 0; j < kLon; ++j) {
      const Vec3 a = point(i, j), b = point(i + 1, j), cc = point(i + 1, j + 1), d = point(i, j + 1);
      for (const Vec3& n : {a, b, cc, a, cc, d}) m.vertex(c + r * n, n, col);
    }
}

// Tube of radius r along a polyline; colours per node. Parallel-transported ring frames
// (Bishop 1975, "There is more than one way to frame a curve").
void add_tube(LitMesh& m, const std::vector<Vec3>& nodes, const std::vector<double>& radius,
              const std::vector<std::array<float, 3>>& colors) {
  constexpr int kSides = 10;
  const std::size_t n = nodes.size();
  if (n < 2) return;
  std::vector<Vec3> tangent(n), normal(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 t = nodes[std::min(i + 1, n - 1)] - nodes[i > 0 ? i - 1 : 0];
    tangent[i] = t.norm() > 0 ? t.normalized() : (i > 0 ? tangent[i - 1] : Vec3::UnitZ());
  }
  normal[0] = any_perpendicular(tangent[0]);
  for (std::size_t i = 1; i < n; ++i) {
    Vec3 p = normal[i - 1] - normal[i - 1].dot(tangent[i]) * tangent[i];
    normal[i] = p.norm() > 1e-9 ? p.normalized() : any_perpendicular(tangent[i]);
  }
  auto ring = [&](std::size_t i, int k) {
    const double a = 2.0 * kPi * k / kSides;
    const Vec3 b = tangent[i].cross(normal[i]);
    return Vec3(std::cos(a) * normal[i] + std::sin(a) * b);
  };
  for (std::size_t i = 0; i + 1 < n; ++i)
    for (int k = 0; k < kSides; ++k) {
      const Vec3 a0 = ring(i, k), a1 = ring(i, k + 1), b0 = ring(i + 1, k), b1 = ring(i + 1, k + 1);
      const auto& ci = colors[i];
      const auto& cj = colors[i + 1];
      m.vertex(nodes[i] + radius[i] * a0, a0, ci);
      m.vertex(nodes[i + 1] + radius[i + 1] * b0, b0, cj);
      m.vertex(nodes[i + 1] + radius[i + 1] * b1, b1, cj);
      m.vertex(nodes[i] + radius[i] * a0, a0, ci);
      m.vertex(nodes[i + 1] + radius[i + 1] * b1, b1, cj);
      m.vertex(nodes[i] + radius[i] * a1, a1, ci);
    }
  add_sphere(m, nodes.back(), radius.back(), colors.back());  // rounded distal end
}

// Arrow from p along f: shaft (cylinder) and head (cone).
void add_arrow(LitMesh& m, const Vec3& p, const Vec3& f, double length, double radius,
               const std::array<float, 3>& col) {
  if (!(length > 0) || f.norm() == 0) return;
  constexpr int kSides = 10;
  const Vec3 t = f.normalized(), n = any_perpendicular(t), b = t.cross(n);
  const double head = std::min(0.35 * length, 6.0 * radius);
  const Vec3 shaft_end = p + t * (length - head), tip = p + t * length;
  for (int k = 0; k < kSides; ++k) {
    const double a0 = 2 * kPi * k / kSides, a1 = 2 * kPi * (k + 1) / kSides;
    const Vec3 r0 = std::cos(a0) * n + std::sin(a0) * b, r1 = std::cos(a1) * n + std::sin(a1) * b;
    for (const auto& [q, nn] : std::array<std::pair<Vec3, Vec3>, 6>{
             {{p + radius * r0, r0}, {shaft_end + radius * r0, r0}, {shaft_end + radius * r1, r1},
              {p + radius * r0, r0}, {shaft_end + radius * r1, r1}, {p + radius * r1, r1}}})
      m.vertex(q, nn, col);
    const double hr = 2.5 * radius;
    m.vertex(shaft_end + hr * r0, r0, col);
    m.vertex(tip, t, col);
    m.vertex(shaft_end + hr * r1, r1, col);
  }
}

std::string clock_text(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) seconds = 0;
  const int minutes = static_cast<int>(seconds / 60.0);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%02d:%04.1f", minutes, seconds - 60.0 * minutes);
  return buf;
}

void draw_hud(Frame& f, const RenderSnapshot& s, int scale, const std::string& extra) {
  if (scale <= 0) scale = 1 + f.height / 384;
  const int line = 9 * scale, x = 3 * scale;
  char force[48];
  std::snprintf(force, sizeof force, "F %.2f N", s.feedback_force_n);
  const auto gc = grade_color(s.tip_grade);
  draw_text(f, x, x, force, scale, 255, 255, 255);
  draw_text(f, x, x + line, std::string("GRADE ") + anatomy::grade_name(s.tip_grade), scale,
            static_cast<std::uint8_t>(gc[0] * 255), static_cast<std::uint8_t>(gc[1] * 255),
            static_cast<std::uint8_t>(gc[2] * 255));
  draw_text(f, x, x + 2 * line, "T " + clock_text(s.time_s), scale, 255, 255, 255);
  draw_text(f, x, x + 3 * line, "FLUORO " + clock_text(s.fluoro_time_s), scale, 255, 255, 255);
  if (!extra.empty()) draw_text(f, x, f.height - line, extra, scale, 255, 255, 160);
}

// Buffers and vertex array of a lit lumen mesh (the full lumen or a level of
// detail): positions and normals 3 floats, colours 4 floats a vertex (attributes
// 0, 1, 2), triangle indices. Vertex data may be updated later; indices not.
void upload_lumen_mesh(const std::vector<float>& positions, const std::vector<float>& normals,
                       const std::vector<float>& colors, const std::vector<std::uint32_t>& indices, GLuint& pos,
                       GLuint& normal, GLuint& color, GLuint& index, GLuint& vao) {
  glCreateBuffers(1, &pos);
  glNamedBufferData(pos, static_cast<GLsizeiptr>(positions.size() * 4), positions.data(), GL_DYNAMIC_DRAW);
  glCreateBuffers(1, &normal);
  glNamedBufferData(normal, static_cast<GLsizeiptr>(normals.size() * 4), normals.data(), GL_DYNAMIC_DRAW);
  glCreateBuffers(1, &color);
  glNamedBufferData(color, static_cast<GLsizeiptr>(colors.size() * 4), colors.data(), GL_DYNAMIC_DRAW);
  glCreateBuffers(1, &index);
  glNamedBufferData(index, static_cast<GLsizeiptr>(indices.size() * 4), indices.data(), GL_STATIC_DRAW);
  glCreateVertexArrays(1, &vao);
  glVertexArrayVertexBuffer(vao, 0, pos, 0, 12);
  glVertexArrayVertexBuffer(vao, 1, normal, 0, 12);
  glVertexArrayVertexBuffer(vao, 2, color, 0, 16);
  for (GLuint a = 0; a < 3; ++a) {
    glEnableVertexArrayAttrib(vao, a);
    glVertexArrayAttribFormat(vao, a, a == 2 ? 4 : 3, GL_FLOAT, GL_FALSE, 0);
    glVertexArrayAttribBinding(vao, a, a);
  }
  glVertexArrayElementBuffer(vao, index);
}

void check_snapshot(const RenderSnapshot& s, std::size_t vertex_count) {
  for (std::size_t i = 0; i < s.wire_nodes.size(); ++i)
    if (!s.wire_nodes[i].allFinite())
      throw InputError("RenderSnapshot.wire_nodes[" + std::to_string(i) + "]", "a non-finite node", "finite metres");
  if (!(s.wire_radius_m >= 0.0) || !std::isfinite(s.wire_radius_m))
    throw InputError("RenderSnapshot.wire_radius_m", std::to_string(s.wire_radius_m), "a finite radius >= 0 (m)");
  for (std::size_t i = 0; i < s.wall.size(); ++i)
    if (s.wall[i].vertex < 0 || static_cast<std::size_t>(s.wall[i].vertex) >= vertex_count ||
        !s.wall[i].displacement.allFinite())
      throw InputError("RenderSnapshot.wall[" + std::to_string(i) + "]",
                       "vertex " + std::to_string(s.wall[i].vertex) + " (or a non-finite displacement)",
                       "a lumen vertex index in [0, " + std::to_string(vertex_count) + ") and finite metres");
}

}  // namespace

// ---------------------------------------------------------------------------

bool same_wall(const std::vector<WallDisplacement>& a, const std::vector<WallDisplacement>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (a[i].vertex != b[i].vertex || a[i].displacement != b[i].displacement) return false;
  return true;
}

struct Renderer::Impl {
  std::shared_ptr<const Scene> scene;
  GlContext context;
  GLuint thickness_prog = 0, wire_prog = 0, composite_prog = 0, lit_prog = 0;
  GLuint lumen_vao = 0, lumen_pos = 0, lumen_normal = 0, lumen_color = 0, lumen_index = 0;
  // The levels of detail (Scene::lumen_lod, Scene::lumen_lod_far): each coarse
  // vertex follows its nearest lumen vertex (source): rest position + that
  // vertex's displacement, its (deformed) normal and its colour. users: CSR,
  // lumen vertex → coarse vertices.
  struct Lod {
    const anatomy::TriangleMesh* mesh = nullptr;
    double error_m = 0.0;
    GLuint vao = 0, pos = 0, normal = 0, color = 0, index = 0;
    std::vector<int> source, users_begin, users;
    std::vector<float> rest, positions, normals, colors;
  };
  std::vector<Lod> lods;         // finest first
  std::vector<int> lod_changed;  // scratch
  int last_3d_level = 0;         // 0: the full lumen, k: lods[k − 1]
  bool fluoro_background_shown = false;
  std::shared_ptr<const anatomy::Volume> ct;  // the fluoroscopy background volume (set_ct replaces it)
  GLuint wire_vao = 0, wire_vbo = 0, lit_vao = 0, lit_vbo = 0, empty_vao = 0;
  GLuint background_tex = 0;
  Target thickness_rt, wire_rt, fluoro_rt, view_rt;
  std::vector<float> base_positions, positions, base_normals, normals;
  std::vector<int> vertex_facet_begin, vertex_facets;  // CSR: the facets around each lumen vertex
  static constexpr std::uint8_t kDisplaced = 1, kPositionChanged = 2, kRenormalled = 4, kNormalChanged = 8;
  std::vector<std::uint8_t> mark;  // per vertex, the flags above (all clear between uploads)
  std::vector<int> displaced;      // vertices moved in the current upload
  std::vector<int> renormalled;    // their 1-ring, normals recomputed in the current upload
  std::vector<int> changed, normal_changed;  // scratch: vertices to upload
  std::vector<WallDisplacement> uploaded_wall;  // the wall the lumen buffers show
  double max_displacement = 0.0;                // m, the largest of the displaced vertices' moves
  // The lumen's index buffer holds its facets in Morton order of their
  // centroids' grid cells, cut into chunks of kChunkFacets with the box of
  // their rest vertices: a partial redraw of the vessel layer draws only the
  // chunks whose box (grown by max_displacement) projects into its scissor.
  struct FacetChunk {
    GLsizei first = 0, count = 0;  // in indices
    Eigen::AlignedBox3d box;
  };
  static constexpr std::size_t kChunkFacets = 1024;
  std::vector<FacetChunk> chunks;
  std::vector<GLsizei> draw_counts;
  std::vector<const void*> draw_offsets;  // scratch for glMultiDrawElements
  std::uint64_t wall_version = 0;               // incremented by every upload that changed them
  Eigen::AlignedBox3d dirty;                    // world box of the facets changed since the chord layer was drawn
  // The vessel chord layer in thickness_rt: valid for this geometry and wall version.
  bool thickness_valid = false;
  CArm thickness_carm;
  std::uint64_t thickness_wall_version = 0;
  VertexGrid grid;
  std::vector<float> colors, halo_distance;  // per vertex: RGBA, distance to the nearest node (inf: none)
  std::vector<int> tinted;                   // vertices coloured by the halo in the current upload
  // tint_wall's last inputs (the halo they painted is in colors).
  bool tint_valid = false, tint_graded = false;
  std::vector<Vec3> tint_nodes;
  std::vector<std::array<float, 3>> tint_colors;
  std::vector<double> tint_halo;
  // Background cache: the geometry and μ_water it was computed for.
  bool have_background = false;
  CArm background_carm;
  double background_mu = 0.0;
  std::vector<float> background;
  float background_min = 0.0f, background_max = 0.0f;
  int background_w = 0, background_h = 0;  // size of background_tex
  struct BackgroundJob {
    std::thread thread;
    std::atomic<bool> done{false}, cancel{false};
    CArm carm;
    double mu = 0.0;
    std::vector<float> result;
  };
  std::unique_ptr<BackgroundJob> job;  // the asynchronous background being computed

  // The rest lumen's bounding sphere (centre: its box's centre; radius: its
  // farthest vertex from there), for the 3D level of detail's nearest depth.
  Vec3 lumen_centre = Vec3::Zero();
  double lumen_radius = 0.0;

  Impl(std::shared_ptr<const Scene> s, const ContextParams& cp)
      : scene(std::move(s)), context(cp), ct(scene, &scene->ct) {
    const std::vector<Vec3>& v = scene->lumen.vertices;
    if (!v.empty()) {
      Vec3 lo = v.front(), hi = v.front();
      for (const Vec3& p : v) {
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
      }
      lumen_centre = 0.5 * (lo + hi);
      for (const Vec3& p : v) lumen_radius = std::max(lumen_radius, (p - lumen_centre).norm());
    }
  }

  // What a level's vertices follow: positions, normals or colours.
  enum class Follow { Position, Normal, Color };

  // The coarse vertices of every level following the listed lumen vertices,
  // updated from `src` (stride floats per vertex; positions: rest + the lumen
  // vertex's displacement).
  void follow(const std::vector<int>& full, Follow what, const std::vector<float>& src) {
    if (full.empty()) return;
    const std::size_t st = what == Follow::Color ? 4 : 3;
    for (Lod& l : lods) {
      std::vector<float>& dst = what == Follow::Position ? l.positions : what == Follow::Normal ? l.normals : l.colors;
      lod_changed.clear();
      for (int v : full) {
        const std::size_t vi = static_cast<std::size_t>(v);
        for (int e = l.users_begin[vi]; e < l.users_begin[vi + 1]; ++e) {
          const int c = l.users[static_cast<std::size_t>(e)];
          const std::size_t ci = static_cast<std::size_t>(c);
          for (std::size_t k = 0; k < st; ++k)
            dst[st * ci + k] = what == Follow::Position
                                   ? l.rest[3 * ci + k] + (positions[3 * vi + k] - base_positions[3 * vi + k])
                                   : src[st * vi + k];
          lod_changed.push_back(c);
        }
      }
      upload_runs(what == Follow::Position ? l.pos : what == Follow::Normal ? l.normal : l.color, dst,
                  static_cast<int>(st), lod_changed);
    }
  }
  ~Impl() { stop_job(); }

  // Deformed wall (render.h): the snapshot's displacements (duplicates summed)
  // on the rest positions, and the angle-weighted normals recomputed for the
  // displaced vertices and their 1-ring (every vertex of a facet incident to a
  // displaced vertex), so the lighting follows the dent. Vertices displaced or
  // re-normalled by the previous upload and not by this one get their rest
  // position and normal back. Only the changed vertices are uploaded, in runs.
  void upload_wall(const RenderSnapshot& snap) {
    check_snapshot(snap, scene->lumen.vertices.size());
    if (same_wall(snap.wall, uploaded_wall)) return;  // the buffers hold this wall already
    uploaded_wall = snap.wall;
    ++wall_version;
    // Dirty box (world): the facets around the previous dent, at their previous positions...
    for (int v : renormalled) dirty.extend(position(v).cast<double>());
    changed.clear();
    for (int v : displaced) {  // back to rest
      const std::size_t i = static_cast<std::size_t>(v);
      for (std::size_t k = 0; k < 3; ++k) positions[3 * i + k] = base_positions[3 * i + k];
      mark[i] |= kPositionChanged;
      changed.push_back(v);
    }
    displaced.clear();
    for (const auto& w : snap.wall) {
      const std::size_t v = static_cast<std::size_t>(w.vertex);
      if (!(mark[v] & kDisplaced)) {
        mark[v] |= kDisplaced;
        displaced.push_back(w.vertex);
        for (std::size_t k = 0; k < 3; ++k) positions[3 * v + k] = base_positions[3 * v + k];
      }
      for (std::size_t k = 0; k < 3; ++k)
        positions[3 * v + k] = static_cast<float>(positions[3 * v + k] + w.displacement[static_cast<int>(k)]);
      if (!(mark[v] & kPositionChanged)) {
        mark[v] |= kPositionChanged;
        changed.push_back(w.vertex);
      }
    }
    // Normals: the previous 1-ring back to rest, the new 1-ring recomputed.
    normal_changed.clear();
    for (int v : renormalled) {
      const std::size_t i = static_cast<std::size_t>(v);
      for (std::size_t k = 0; k < 3; ++k) normals[3 * i + k] = base_normals[3 * i + k];
      mark[i] |= kNormalChanged;
      normal_changed.push_back(v);
    }
    renormalled.clear();
    for (int v : displaced)
      for (int e = vertex_facet_begin[static_cast<std::size_t>(v)]; e < vertex_facet_begin[static_cast<std::size_t>(v) + 1]; ++e)
        for (int u : scene->lumen.facets[static_cast<std::size_t>(vertex_facets[static_cast<std::size_t>(e)])]) {
          const std::size_t ui = static_cast<std::size_t>(u);
          if (mark[ui] & kRenormalled) continue;
          mark[ui] |= kRenormalled;
          renormalled.push_back(u);
          if (!(mark[ui] & kNormalChanged)) {
            mark[ui] |= kNormalChanged;
            normal_changed.push_back(u);
          }
        }
    for (int v : renormalled) {
      const Eigen::Vector3f n = deformed_normal(v);
      for (int k = 0; k < 3; ++k) normals[3 * static_cast<std::size_t>(v) + static_cast<std::size_t>(k)] = n[k];
    }
    // ... and around the new dent, at the new positions.
    for (int v : renormalled) dirty.extend(position(v).cast<double>());
    max_displacement = 0.0;
    for (int v : displaced)
      max_displacement = std::max(
          max_displacement, static_cast<double>((position(v) - Eigen::Map<const Eigen::Vector3f>(
                                                                   base_positions.data() + 3 * static_cast<std::size_t>(v)))
                                                    .norm()));
    upload_runs(lumen_pos, positions, 3, changed);
    upload_runs(lumen_normal, normals, 3, normal_changed);
    follow(changed, Follow::Position, positions);
    follow(normal_changed, Follow::Normal, normals);
    for (int v : changed) mark[static_cast<std::size_t>(v)] &= static_cast<std::uint8_t>(~kPositionChanged);
    for (int v : normal_changed) mark[static_cast<std::size_t>(v)] &= static_cast<std::uint8_t>(~kNormalChanged);
    for (int v : displaced) mark[static_cast<std::size_t>(v)] &= static_cast<std::uint8_t>(~kDisplaced);
    for (int v : renormalled) mark[static_cast<std::size_t>(v)] &= static_cast<std::uint8_t>(~kRenormalled);
  }

  Eigen::Vector3f position(int v) const {
    const std::size_t i = 3 * static_cast<std::size_t>(v);
    return {positions[i], positions[i + 1], positions[i + 2]};
  }

  // Angle-weighted vertex normal (Thürmer & Wüthrich 1998, as anatomy::vertex_normals)
  // over the current (deformed) positions.
  Eigen::Vector3f deformed_normal(int v) const {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (int e = vertex_facet_begin[static_cast<std::size_t>(v)]; e < vertex_facet_begin[static_cast<std::size_t>(v) + 1]; ++e) {
      const auto& f = scene->lumen.facets[static_cast<std::size_t>(vertex_facets[static_cast<std::size_t>(e)])];
      int c = 0;
      while (f[static_cast<std::size_t>(c)] != v) ++c;
      const Eigen::Vector3d p = position(v).cast<double>();
      const Eigen::Vector3d q = position(f[static_cast<std::size_t>((c + 1) % 3)]).cast<double>();
      const Eigen::Vector3d r = position(f[static_cast<std::size_t>((c + 2) % 3)]).cast<double>();
      const Eigen::Vector3d n = (q - p).cross(r - p);
      const double nn = n.norm(), denom = (q - p).norm() * (r - p).norm();
      if (!(nn > 0.0) || !(denom > 0.0)) continue;
      sum += std::acos(std::clamp((q - p).dot(r - p) / denom, -1.0, 1.0)) * (n / nn);
    }
    const double len = sum.norm();
    return len > 0.0 ? Eigen::Vector3f((sum / len).cast<float>()) : Eigen::Vector3f::Zero();
  }

  // glNamedBufferSubData of the listed vertices (stride floats each), sorted and
  // merged into runs with gaps of at most kRunGap vertices.
  // A dense list (at least a quarter of the span between its least and
  // greatest vertex, e.g. the grade halo's recoloured vertices, thousands per
  // frame) is uploaded as that one span, unsorted: sorting it cost more than
  // the copy (std::sort of the halo's lists: ~1 ms of the 3D view's CPU).
  void upload_runs(GLuint buffer, const std::vector<float>& data, int stride, std::vector<int>& vertices) {
    if (vertices.empty()) return;
    const auto [least, greatest] = std::minmax_element(vertices.begin(), vertices.end());
    if (4 * vertices.size() >= static_cast<std::size_t>(*greatest - *least + 1)) {
      const std::size_t bytes = sizeof(float) * static_cast<std::size_t>(stride);
      glNamedBufferSubData(buffer, static_cast<GLintptr>(static_cast<std::size_t>(*least) * bytes),
                           static_cast<GLsizeiptr>(static_cast<std::size_t>(*greatest - *least + 1) * bytes),
                           data.data() + static_cast<std::size_t>(stride) * static_cast<std::size_t>(*least));
      return;
    }
    std::sort(vertices.begin(), vertices.end());
    constexpr int kRunGap = 32;
    std::size_t a = 0;
    while (a < vertices.size()) {
      std::size_t b = a;
      while (b + 1 < vertices.size() && vertices[b + 1] - vertices[b] <= kRunGap) ++b;
      const int lo = vertices[a], hi = vertices[b];
      const std::size_t bytes = sizeof(float) * static_cast<std::size_t>(stride);
      glNamedBufferSubData(buffer, static_cast<GLintptr>(static_cast<std::size_t>(lo) * bytes),
                           static_cast<GLsizeiptr>(static_cast<std::size_t>(hi - lo + 1) * bytes),
                           data.data() + static_cast<std::size_t>(stride) * static_cast<std::size_t>(lo));
      a = b + 1;
    }
  }

  // The grade halo (render.h): wall vertices near a wire node take its grade
  // colour. The same nodes, colours and reaches as the last call paint the
  // same halo: nothing to do (the wire at rest, e.g. holding at the target).
  void tint_wall(const std::vector<Vec3>& nodes, const std::vector<std::array<float, 3>>& node_colors,
                 const std::vector<double>& node_halo, bool graded) {
    if (tint_valid && graded == tint_graded && nodes == tint_nodes && node_colors == tint_colors &&
        node_halo == tint_halo)
      return;
    tint_valid = true;
    tint_graded = graded;
    tint_nodes = nodes;
    tint_colors = node_colors;
    tint_halo = node_halo;
    int lo = static_cast<int>(halo_distance.size()), hi = -1;
    std::vector<int>& recoloured = changed;  // scratch (upload_wall is done with it)
    recoloured = tinted;
    for (int v : tinted) {
      const std::size_t i = static_cast<std::size_t>(v);
      for (std::size_t k = 0; k < 3; ++k) colors[4 * i + k] = kWallColor[k];
      halo_distance[i] = std::numeric_limits<float>::infinity();
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    tinted.clear();
    if (graded) {
      std::size_t last = nodes.size();  // the last node whose halo was painted
      for (std::size_t n = 0; n < nodes.size(); ++n) {
        const double halo = node_halo[n];
        if (!(halo > 0)) continue;
        // Closely spaced nodes of one grade paint the same halo: skip a node within a
        // quarter halo of the last painted one unless its grade differs or it is the tip.
        if (last < nodes.size() && n + 1 < nodes.size() && node_colors[n] == node_colors[last] &&
            (nodes[n] - nodes[last]).norm() < 0.25 * halo)
          continue;
        last = n;
        // The cells the ball of radius `halo` around the node overlaps.
        const auto c0 = grid.cell_of(nodes[n] - Vec3::Constant(halo));
        const auto c1 = grid.cell_of(nodes[n] + Vec3::Constant(halo));
        const double halo2 = halo * halo;
        // A cell whose box lies farther than the halo (plus 1 µm against the rounding
        // of its bounds) holds no vertex within it: skipped (about half of the cube).
        const double cull2 = halo2 + 1e-12;
        auto gap = [&](int a, int c) {  // the node's distance from cell c's slab along axis a
          const double x = nodes[n][a], b0 = grid.origin[a] + c * grid.cell, b1 = b0 + grid.cell;
          return x < b0 ? b0 - x : x > b1 ? x - b1 : 0.0;
        };
        for (int k = c0[2]; k <= c1[2]; ++k) {
          const double gz = gap(2, k), gz2 = gz * gz;
          if (gz2 > cull2) continue;
          for (int j = c0[1]; j <= c1[1]; ++j) {
            const double gy = gap(1, j), gyz2 = gz2 + gy * gy;
            if (gyz2 > cull2) continue;
            for (int i = c0[0]; i <= c1[0]; ++i) {
              const double gx = gap(0, i);
              if (gyz2 + gx * gx > cull2) continue;
              const int cell = grid.index(i, j, k);
              for (int e = grid.begin[static_cast<std::size_t>(cell)]; e < grid.begin[static_cast<std::size_t>(cell) + 1]; ++e) {
                const int v = grid.ids[static_cast<std::size_t>(e)];
                const std::size_t vi = static_cast<std::size_t>(v);
                const double d2 = (scene->lumen.vertices[vi] - nodes[n]).squaredNorm();
                if (!(d2 < halo2)) continue;
                const float d = static_cast<float>(std::sqrt(d2));
                if (!(d < halo_distance[vi])) continue;
                if (halo_distance[vi] == std::numeric_limits<float>::infinity()) {
                  tinted.push_back(v);
                  recoloured.push_back(v);
                }
                halo_distance[vi] = d;
                const float q = d / static_cast<float>(halo), w = 1.0f - q * q;  // fade to the wall colour
                for (std::size_t q = 0; q < 3; ++q) colors[4 * vi + q] = kWallColor[q] + (node_colors[n][q] - kWallColor[q]) * w;
                lo = std::min(lo, v);
                hi = std::max(hi, v);
              }
            }
          }
        }
      }
    }
    if (hi >= lo)
      glNamedBufferSubData(lumen_color, static_cast<GLintptr>(lo) * 16, static_cast<GLsizeiptr>(hi - lo + 1) * 16,
                           colors.data() + 4 * static_cast<std::size_t>(lo));
    follow(recoloured, Follow::Color, colors);
  }

  // The background L_ct for (carm, mu). Synchronous: computed now if the cache
  // does not match. Asynchronous (FluoroSettings::background_async): a worker
  // thread computes it (at a lower scheduling priority, on the CPUs the calling
  // thread may use) and the frames meanwhile show the previous background, or
  // none (zeros) when there is none of this image size; a newer geometry
  // cancels a job still running for an older one.
  void ensure_background(const CArm& carm, double mu, bool async) {
    const auto matches = [&](const CArm& c, double m) { return m == mu && same_projection(c, carm); };
    if (have_background && matches(background_carm, background_mu)) {
      stop_job();
      return;
    }
    if (!async) {
      stop_job();
      install_background(carm, mu, ct_line_integrals(*ct, carm, mu));
      return;
    }
    if (job) {
      if (job->done.load(std::memory_order_acquire)) {
        job->thread.join();
        const bool ours = matches(job->carm, job->mu);
        if (ours) install_background(carm, mu, std::move(job->result));
        job.reset();
        if (ours) return;
      } else if (matches(job->carm, job->mu)) {
        return;  // still computing: keep showing what there is
      } else {
        stop_job();
      }
    }
    job = std::make_unique<BackgroundJob>();
    job->carm = carm;
    job->mu = mu;
    BackgroundJob* j = job.get();
    // Nice 10 while a background of this size is on screen (the frames keep their
    // CPU; the old angle's image is still useful); nice 0 when there is none to
    // show (the frames without it are of little use, and on a loaded CPU a nice-10
    // job is starved for tens of seconds).
    const bool showing = background_w == carm.pixels_u && background_h == carm.pixels_v && background_max > 0.0f;
    job->thread = std::thread([j, ct = ct, nice = showing ? 10 : 0] {  // the job keeps its volume alive
      if (nice) setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), nice);  // per-thread nice (setpriority(2))
      j->result = ct_line_integrals(*ct, j->carm, j->mu, &j->cancel);
      j->done.store(true, std::memory_order_release);
    });
    if (background_w != carm.pixels_u || background_h != carm.pixels_v) {
      // Nothing of this size to show meanwhile: no background.
      have_background = false;
      background.assign(static_cast<std::size_t>(carm.pixels_u) * static_cast<std::size_t>(carm.pixels_v), 0.0f);
      background_min = background_max = 0.0f;
      upload_background_texture(carm.pixels_u, carm.pixels_v);
    }
  }

  bool background_pending() const { return job != nullptr; }
  bool background_ready() const { return job != nullptr && job->done.load(std::memory_order_acquire); }

  void stop_job() {
    if (!job) return;
    job->cancel.store(true, std::memory_order_relaxed);
    job->thread.join();
    job.reset();
  }

  void install_background(const CArm& carm, double mu, std::vector<float> values) {
    background = std::move(values);
    background_carm = carm;
    background_mu = mu;
    have_background = true;
    // Window statistics over the rays that cross the volume (L > 0).
    background_min = std::numeric_limits<float>::infinity();
    background_max = 0.0f;
    for (float l : background)
      if (l > 0.0f) {
        background_min = std::min(background_min, l);
        background_max = std::max(background_max, l);
      }
    if (background_max == 0.0f) background_min = 0.0f;
    upload_background_texture(carm.pixels_u, carm.pixels_v);
  }

  void upload_background_texture(int w, int h) {
    if (!background_tex || background_w != w || background_h != h) {
      if (background_tex) glDeleteTextures(1, &background_tex);
      glCreateTextures(GL_TEXTURE_2D, 1, &background_tex);
      glTextureStorage2D(background_tex, 1, GL_R32F, w, h);
      glTextureParameteri(background_tex, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
      glTextureParameteri(background_tex, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
      background_w = w;
      background_h = h;
    }
    glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
    glTextureSubImage2D(background_tex, 0, 0, 0, w, h, GL_RED, GL_FLOAT, background.data());
  }

  // Renders t_vessel into thickness_rt (bound on return).
  // With `region` (a world box), only the pixels its projection covers (plus a
  // 2-pixel margin) are cleared and redrawn (scissor); a box reaching behind the
  // source redraws everything.
  void thickness_pass(const CArm& carm, const Eigen::AlignedBox3d* region = nullptr) {
    const int W = carm.pixels_u, H = carm.pixels_v;
    thickness_rt.ensure(W, H, GL_R32F, false);
    glBindFramebuffer(GL_FRAMEBUFFER, thickness_rt.fbo);
    glViewport(0, 0, W, H);
    bool scissor = false;
    std::array<double, 4> scissor_px{};  // columns x0..x1, image rows r0..r1 (pixel centres)
    if (region) {
      Eigen::AlignedBox2d px;
      bool in_front = true;
      for (int c = 0; c < 8 && in_front; ++c) {
        const auto p = project_to_pixel(carm, region->corner(static_cast<Eigen::AlignedBox3d::CornerType>(c)));
        if (p) px.extend(*p); else in_front = false;
      }
      if (in_front) {
        // Pixel (col, row) has its centre at (col, row), row 0 at the top; GL rows are bottom-up.
        const int x0 = std::max(0, static_cast<int>(std::floor(px.min().x())) - 2);
        const int x1 = std::min(W - 1, static_cast<int>(std::ceil(px.max().x())) + 2);
        const int r0 = std::max(0, static_cast<int>(std::floor(px.min().y())) - 2);
        const int r1 = std::min(H - 1, static_cast<int>(std::ceil(px.max().y())) + 2);
        if (x1 < x0 || r1 < r0) return;  // the change projects off the image
        glEnable(GL_SCISSOR_TEST);
        glScissor(x0, H - 1 - r1, x1 - x0 + 1, r1 - r0 + 1);
        scissor = true;
        scissor_px = {static_cast<double>(x0), static_cast<double>(x1), static_cast<double>(r0), static_cast<double>(r1)};
      }
    }
    // The chunks to draw: all, or (scissored) those whose box may reach a pixel
    // centre of the scissor (their projection lies within the projected
    // corners' hull; a box reaching behind the source is drawn). A pixel's sum
    // then adds the same facets in the same order as a full redraw.
    draw_counts.clear();
    draw_offsets.clear();
    for (const FacetChunk& ch : chunks) {
      bool draw = true;
      if (scissor) {
        const Eigen::AlignedBox3d box(ch.box.min() - Vec3::Constant(max_displacement + 1e-4),
                                      ch.box.max() + Vec3::Constant(max_displacement + 1e-4));
        Eigen::AlignedBox2d px;
        bool in_front = true;
        for (int c = 0; c < 8 && in_front; ++c) {
          const auto p = project_to_pixel(carm, box.corner(static_cast<Eigen::AlignedBox3d::CornerType>(c)));
          if (p) px.extend(*p); else in_front = false;
        }
        draw = !in_front || !(px.max().x() < scissor_px[0] - 1.0 || px.min().x() > scissor_px[1] + 1.0 ||
                              px.max().y() < scissor_px[2] - 1.0 || px.min().y() > scissor_px[3] + 1.0);
      }
      if (!draw) continue;
      const void* offset = reinterpret_cast<const void*>(static_cast<std::uintptr_t>(ch.first) * sizeof(std::uint32_t));
      if (!draw_counts.empty() &&
          static_cast<const char*>(draw_offsets.back()) + draw_counts.back() * sizeof(std::uint32_t) == offset)
        draw_counts.back() += ch.count;  // adjacent: one range
      else {
        draw_counts.push_back(ch.count);
        draw_offsets.push_back(offset);
      }
    }
    const float zero[4] = {0, 0, 0, 0};
    glClearBufferfv(GL_COLOR, 0, zero);
    glDisable(GL_DEPTH_TEST);
    glDisable(GL_CULL_FACE);
    glEnable(GL_BLEND);
    glBlendEquation(GL_FUNC_ADD);
    glBlendFunc(GL_ONE, GL_ONE);
    // The fluoroscopy matrix mirrors the image (u·(v×d) = −1, carm.h): a facet facing the
    // source (outward normal towards S, the ray enters the lumen) is clockwise in window space.
    glFrontFace(GL_CW);
    glUseProgram(thickness_prog);
    const double near = 0.05 * carm.source_to_isocenter_m, far = 2.0 * carm.source_to_detector_m;
    set_mat4(thickness_prog, "mvp", fluoro_matrix(carm, near, far));
    const Vec3 S = carm_source(carm);
    glUniform3f(uniform(thickness_prog, "source"), static_cast<float>(S.x()), static_cast<float>(S.y()),
                static_cast<float>(S.z()));
    glUniform1f(uniform(thickness_prog, "offset"), static_cast<float>(carm.source_to_isocenter_m));
    glBindVertexArray(lumen_vao);
    if (!draw_counts.empty())
      glMultiDrawElements(GL_TRIANGLES, draw_counts.data(), GL_UNSIGNED_INT, draw_offsets.data(),
                          static_cast<GLsizei>(draw_counts.size()));
    glFrontFace(GL_CCW);
    glDisable(GL_BLEND);
    if (scissor) glDisable(GL_SCISSOR_TEST);
  }

  void wire_pass(const RenderSnapshot& s, const FluoroSettings& fs) {
    const CArm& carm = s.carm;
    const int W = carm.pixels_u, H = carm.pixels_v;
    wire_rt.ensure(W, H, GL_R32F, false);
    glBindFramebuffer(GL_FRAMEBUFFER, wire_rt.fbo);
    glViewport(0, 0, W, H);
    const float zero[4] = {0, 0, 0, 0};
    glClearBufferfv(GL_COLOR, 0, zero);
    const std::size_t n = s.wire_nodes.size();
    if (n == 0) return;
    // Per node: pixel position, half-width (px) and amplitude 2 r μ (scaled for sub-pixel wires).
    const CArmAxes axes = carm_axes(carm.primary_rad, carm.secondary_rad);
    const Vec3 S = carm_source(carm);
    const double pitch = std::sqrt(carm.detector_width_m / W * carm.detector_height_m / H);
    std::vector<Eigen::Vector2d> px(n);
    std::vector<double> hw(n), amp(n);
    std::vector<bool> visible(n);
    for (std::size_t i = 0; i < n; ++i) {
      const bool tip = static_cast<int>(n - i) <= s.radiopaque_tip_nodes;
      const double r = s.wire_radius_m * (tip ? fs.tip_width_scale : 1.0);
      const double mu = tip ? fs.mu_tip_per_m : fs.mu_wire_per_m;
      const auto p = project_to_pixel(carm, s.wire_nodes[i]);
      visible[i] = p.has_value();
      if (!p) continue;
      px[i] = *p;
      const double z = (s.wire_nodes[i] - S).dot(axes.d);
      const double true_hw = r * carm.source_to_detector_m / z / pitch;  // magnified radius, px
      hw[i] = std::max(true_hw, fs.min_wire_half_width_px);
      amp[i] = 2.0 * r * mu * (true_hw / hw[i]);
    }
    std::vector<float> v;  // pixel.xy, local.xy, amplitude
    auto put = [&](const Eigen::Vector2d& p, double lx, double ly, double a) {
      v.insert(v.end(), {static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(lx),
                         static_cast<float>(ly), static_cast<float>(a)});
    };
    for (std::size_t i = 0; i < n; ++i) {
      if (!visible[i]) continue;
      // Round cap (a disc of the node's half-width).
      const double h = hw[i] + 0.0;
      const Eigen::Vector2d c = px[i];
      const Eigen::Vector2d q[4] = {c + Eigen::Vector2d(-h, -h), c + Eigen::Vector2d(h, -h), c + Eigen::Vector2d(h, h),
                                    c + Eigen::Vector2d(-h, h)};
      const double l[4][2] = {{-1, -1}, {1, -1}, {1, 1}, {-1, 1}};
      for (int k : {0, 1, 2, 0, 2, 3}) put(q[k], l[k][0], l[k][1], amp[i]);
      if (i + 1 < n && visible[i + 1]) {
        const Eigen::Vector2d d = px[i + 1] - px[i];
        if (d.norm() > 1e-6) {
          const Eigen::Vector2d nn = Eigen::Vector2d(-d.y(), d.x()).normalized();
          const Eigen::Vector2d a0 = px[i] + nn * hw[i], a1 = px[i] - nn * hw[i], b0 = px[i + 1] + nn * hw[i + 1],
                                b1 = px[i + 1] - nn * hw[i + 1];
          put(a0, 0, 1, amp[i]); put(a1, 0, -1, amp[i]); put(b1, 0, -1, amp[i + 1]);
          put(a0, 0, 1, amp[i]); put(b1, 0, -1, amp[i + 1]); put(b0, 0, 1, amp[i + 1]);
        }
      }
    }
    glNamedBufferData(wire_vbo, static_cast<GLsizeiptr>(v.size() * sizeof(float)), v.data(), GL_STREAM_DRAW);
    glUseProgram(wire_prog);
    glUniform2f(uniform(wire_prog, "size"), static_cast<float>(W), static_cast<float>(H));
    glEnable(GL_BLEND);
    glBlendEquation(GL_MAX);  // overlapping caps and segments: the thickest wins
    glDisable(GL_DEPTH_TEST);
    glDisable(GL_CULL_FACE);
    glBindVertexArray(wire_vao);
    glDrawArrays(GL_TRIANGLES, 0, static_cast<GLsizei>(v.size() / 5));
    glBlendEquation(GL_FUNC_ADD);
    glDisable(GL_BLEND);
  }
};

Renderer::Renderer(std::shared_ptr<const Scene> scene, const ContextParams& context) {
  if (!scene) throw InputError("Renderer", "a null scene", "a Scene from make_scene");
  impl_ = std::make_unique<Impl>(std::move(scene), context);
  Impl& m = *impl_;
  m.thickness_prog = link(kFluoroMeshVs, kThicknessFs);
  m.wire_prog = link(kWireVs, kWireFs);
  m.composite_prog = link(kFullscreenVs, kCompositeFs);
  m.lit_prog = link(kLitVs, kLitFs);
  const Scene& sc = *m.scene;
  const std::size_t nv = sc.lumen.vertices.size();
  m.base_positions.resize(nv * 3);
  std::vector<float>& normals = m.base_normals;
  normals.resize(nv * 3);
  std::vector<float>& colors = m.colors;
  colors.resize(nv * 4);
  m.halo_distance.assign(nv, std::numeric_limits<float>::infinity());
  m.grid.build(sc.lumen.vertices);
  for (std::size_t i = 0; i < nv; ++i) {
    const auto& c = kWallColor;
    for (int k = 0; k < 3; ++k) {
      m.base_positions[3 * i + static_cast<std::size_t>(k)] = static_cast<float>(sc.lumen.vertices[i][k]);
      normals[3 * i + static_cast<std::size_t>(k)] = i < sc.lumen_normals.size() ? static_cast<float>(sc.lumen_normals[i][k]) : 0.0f;
      colors[4 * i + static_cast<std::size_t>(k)] = c[static_cast<std::size_t>(k)];
    }
    colors[4 * i + 3] = 1.0f;
  }
  m.positions = m.base_positions;
  m.normals = m.base_normals;
  m.mark.assign(nv, 0);
  m.vertex_facet_begin.assign(nv + 1, 0);
  for (const auto& f : sc.lumen.facets)
    for (int v : f) ++m.vertex_facet_begin[static_cast<std::size_t>(v) + 1];
  for (std::size_t i = 1; i <= nv; ++i) m.vertex_facet_begin[i] += m.vertex_facet_begin[i - 1];
  m.vertex_facets.resize(sc.lumen.facets.size() * 3);
  {
    std::vector<int> fill(m.vertex_facet_begin.begin(), m.vertex_facet_begin.end() - 1);
    for (std::size_t f = 0; f < sc.lumen.facets.size(); ++f)
      for (int v : sc.lumen.facets[f]) m.vertex_facets[static_cast<std::size_t>(fill[static_cast<std::size_t>(v)]++)] = static_cast<int>(f);
  }
  // The facets in Morton order of their centroids' grid cells (Morton 1966:
  // the interleaved bits of the cell coordinates), cut into chunks.
  std::vector<std::uint32_t> indices;
  {
    const auto spread = [](std::uint64_t x) {  // 21 bits → every third bit
      x &= 0x1FFFFF;
      x = (x | x << 32) & 0x1F00000000FFFFull;
      x = (x | x << 16) & 0x1F0000FF0000FFull;
      x = (x | x << 8) & 0x100F00F00F00F00Full;
      x = (x | x << 4) & 0x10C30C30C30C30C3ull;
      x = (x | x << 2) & 0x1249249249249249ull;
      return x;
    };
    const std::size_t nf = sc.lumen.facets.size();
    std::vector<std::pair<std::uint64_t, std::uint32_t>> order(nf);
    for (std::size_t f = 0; f < nf; ++f) {
      const auto& t = sc.lumen.facets[f];
      const Vec3 c = (sc.lumen.vertices[static_cast<std::size_t>(t[0])] + sc.lumen.vertices[static_cast<std::size_t>(t[1])] +
                      sc.lumen.vertices[static_cast<std::size_t>(t[2])]) / 3.0;
      const auto cell = m.grid.cell_of(c);
      order[f] = {spread(static_cast<std::uint64_t>(cell[0])) | spread(static_cast<std::uint64_t>(cell[1])) << 1 |
                      spread(static_cast<std::uint64_t>(cell[2])) << 2,
                  static_cast<std::uint32_t>(f)};
    }
    std::stable_sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    indices.reserve(nf * 3);
    for (std::size_t k = 0; k < nf; ++k) {
      if (k % Impl::kChunkFacets == 0) {
        Impl::FacetChunk& ch = m.chunks.emplace_back();
        ch.first = static_cast<GLsizei>(indices.size());
      }
      Impl::FacetChunk& ch = m.chunks.back();
      for (int v : sc.lumen.facets[order[k].second]) {
        indices.push_back(static_cast<std::uint32_t>(v));
        ch.box.extend(sc.lumen.vertices[static_cast<std::size_t>(v)]);
      }
      ch.count += 3;
    }
  }
  upload_lumen_mesh(m.positions, normals, colors, indices, m.lumen_pos, m.lumen_normal, m.lumen_color, m.lumen_index,
                    m.lumen_vao);

  for (const auto& [mesh, error] : {std::pair{&sc.lumen_lod, sc.lumen_lod_error_m}, std::pair{&sc.lumen_lod_far, sc.lumen_lod_far_error_m}}) {
    if (mesh->facets.empty()) continue;
    Impl::Lod& l = m.lods.emplace_back();
    l.mesh = mesh;
    l.error_m = error;
    // Each coarse vertex follows its nearest lumen vertex (the grid's cells around it,
    // widening until one holds a vertex).
    const auto& lod = *mesh;
    const std::size_t nc = lod.vertices.size();
    l.source.resize(nc);
    for (std::size_t c = 0; c < nc; ++c) {
      const Vec3& p = lod.vertices[c];
      const auto cc = m.grid.cell_of(p);
      int best = -1;
      double best_d2 = std::numeric_limits<double>::infinity();
      for (int ring = 2; best < 0; ++ring) {  // ±2 cells: exact, as the lumen vertices lie within a cell of the coarse surface
        for (int k = std::max(0, cc[2] - ring); k <= std::min(m.grid.dims[2] - 1, cc[2] + ring); ++k)
          for (int j = std::max(0, cc[1] - ring); j <= std::min(m.grid.dims[1] - 1, cc[1] + ring); ++j)
            for (int i = std::max(0, cc[0] - ring); i <= std::min(m.grid.dims[0] - 1, cc[0] + ring); ++i) {
              const int cell = m.grid.index(i, j, k);
              for (int e = m.grid.begin[static_cast<std::size_t>(cell)]; e < m.grid.begin[static_cast<std::size_t>(cell) + 1]; ++e) {
                const int v = m.grid.ids[static_cast<std::size_t>(e)];
                const double d2 = (sc.lumen.vertices[static_cast<std::size_t>(v)] - p).squaredNorm();
                if (d2 < best_d2) {
                  best_d2 = d2;
                  best = v;
                }
              }
            }
        if (ring > std::max({m.grid.dims[0], m.grid.dims[1], m.grid.dims[2]})) break;
      }
      l.source[c] = std::max(best, 0);
    }
    l.users_begin.assign(nv + 1, 0);
    for (int v : l.source) ++l.users_begin[static_cast<std::size_t>(v) + 1];
    for (std::size_t i = 1; i <= nv; ++i) l.users_begin[i] += l.users_begin[i - 1];
    l.users.resize(nc);
    std::vector<int> fill(l.users_begin.begin(), l.users_begin.end() - 1);
    for (std::size_t c = 0; c < nc; ++c)
      l.users[static_cast<std::size_t>(fill[static_cast<std::size_t>(l.source[c])]++)] = static_cast<int>(c);
    l.rest.resize(3 * nc);
    l.normals.resize(3 * nc);
    l.colors.resize(4 * nc);
    for (std::size_t c = 0; c < nc; ++c) {
      const std::size_t v = static_cast<std::size_t>(l.source[c]);
      for (std::size_t k = 0; k < 3; ++k) {
        l.rest[3 * c + k] = static_cast<float>(lod.vertices[c][static_cast<int>(k)]);
        l.normals[3 * c + k] = normals[3 * v + k];
      }
      for (std::size_t k = 0; k < 4; ++k) l.colors[4 * c + k] = colors[4 * v + k];
    }
    l.positions = l.rest;
    std::vector<std::uint32_t> lod_indices;
    lod_indices.reserve(lod.facets.size() * 3);
    for (const auto& f : lod.facets)
      for (int v : f) lod_indices.push_back(static_cast<std::uint32_t>(v));
    upload_lumen_mesh(l.positions, l.normals, l.colors, lod_indices, l.pos, l.normal, l.color, l.index, l.vao);
  }

  glCreateBuffers(1, &m.wire_vbo);
  glCreateVertexArrays(1, &m.wire_vao);
  glVertexArrayVertexBuffer(m.wire_vao, 0, m.wire_vbo, 0, 20);
  const GLint wire_sizes[3] = {2, 2, 1};
  const GLuint wire_offsets[3] = {0, 8, 16};
  for (GLuint a = 0; a < 3; ++a) {
    glEnableVertexArrayAttrib(m.wire_vao, a);
    glVertexArrayAttribFormat(m.wire_vao, a, wire_sizes[a], GL_FLOAT, GL_FALSE, wire_offsets[a]);
    glVertexArrayAttribBinding(m.wire_vao, a, 0);
  }
  glCreateBuffers(1, &m.lit_vbo);
  glCreateVertexArrays(1, &m.lit_vao);
  glVertexArrayVertexBuffer(m.lit_vao, 0, m.lit_vbo, 0, 40);
  const GLint lit_sizes[3] = {3, 3, 4};
  const GLuint lit_offsets[3] = {0, 12, 24};
  for (GLuint a = 0; a < 3; ++a) {
    glEnableVertexArrayAttrib(m.lit_vao, a);
    glVertexArrayAttribFormat(m.lit_vao, a, lit_sizes[a], GL_FLOAT, GL_FALSE, lit_offsets[a]);
    glVertexArrayAttribBinding(m.lit_vao, a, 0);
  }
  glCreateVertexArrays(1, &m.empty_vao);
  if (glGetError() != GL_NO_ERROR) throw RenderError("Renderer: GL error while uploading the scene");
}

Renderer::~Renderer() {
  if (!impl_) return;
  Impl& m = *impl_;
  try {
    m.context.make_current();
  } catch (const RenderError&) {
    return;
  }
  for (GLuint p : {m.thickness_prog, m.wire_prog, m.composite_prog, m.lit_prog}) glDeleteProgram(p);
  for (GLuint b : {m.lumen_pos, m.lumen_normal, m.lumen_color, m.lumen_index, m.wire_vbo, m.lit_vbo})
    if (b) glDeleteBuffers(1, &b);
  for (GLuint a : {m.lumen_vao, m.wire_vao, m.lit_vao, m.empty_vao})
    if (a) glDeleteVertexArrays(1, &a);
  for (const Impl::Lod& l : m.lods) {
    for (GLuint b : {l.pos, l.normal, l.color, l.index})
      if (b) glDeleteBuffers(1, &b);
    if (l.vao) glDeleteVertexArrays(1, &l.vao);
  }
  if (m.background_tex) glDeleteTextures(1, &m.background_tex);
  m.thickness_rt.release();
  m.wire_rt.release();
  m.fluoro_rt.release();
  m.view_rt.release();
}

bool Renderer::background_pending() const { return impl_->background_pending(); }

void Renderer::set_ct(std::shared_ptr<const anatomy::Volume> ct) {
  if (!ct) throw InputError("Renderer::set_ct", "a null volume", "a CT volume (blood_filled_ct)");
  if (ct->voxels.size() != ct->geometry.voxel_count())
    throw InputError("Renderer::set_ct", std::to_string(ct->voxels.size()) + " voxels",
                     std::to_string(ct->geometry.voxel_count()) + " (the geometry's size)");
  Impl& m = *impl_;
  m.context.make_current();
  m.stop_job();
  m.ct = std::move(ct);
  m.have_background = false;  // recomputed for the next frame (asynchronously: the old one shows meanwhile)
}

bool Renderer::background_shown() const { return impl_->fluoro_background_shown; }

bool Renderer::last_3d_used_lod() const { return impl_->last_3d_level > 0; }
int Renderer::last_3d_lod_level() const { return impl_->last_3d_level; }
bool Renderer::background_ready() const { return impl_->background_ready(); }

std::string Renderer::gl_renderer() const { return impl_->context.renderer(); }

const std::vector<float>& Renderer::background_line_integral(const CArm& carm, double mu_water_per_m) {
  impl_->context.make_current();
  impl_->ensure_background(carm, mu_water_per_m, false);
  return impl_->background;
}

std::vector<float> Renderer::vessel_thickness(const RenderSnapshot& snapshot) {
  Impl& m = *impl_;
  validate_carm(snapshot.carm);
  m.context.make_current();
  m.upload_wall(snapshot);
  m.thickness_pass(snapshot.carm);
  m.dirty.setEmpty();
  m.thickness_valid = true;
  m.thickness_carm = snapshot.carm;
  m.thickness_wall_version = m.wall_version;
  const int W = snapshot.carm.pixels_u, H = snapshot.carm.pixels_v;
  std::vector<float> gl_rows(static_cast<std::size_t>(W) * static_cast<std::size_t>(H)), out(gl_rows.size());
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadPixels(0, 0, W, H, GL_RED, GL_FLOAT, gl_rows.data());
  for (int y = 0; y < H; ++y)
    std::copy_n(gl_rows.data() + static_cast<std::size_t>(H - 1 - y) * static_cast<std::size_t>(W),
                static_cast<std::size_t>(W), out.data() + static_cast<std::size_t>(y) * static_cast<std::size_t>(W));
  return out;
}

std::vector<Eigen::Vector3f> Renderer::deformed_normals(const RenderSnapshot& snapshot) {
  Impl& m = *impl_;
  m.context.make_current();
  m.upload_wall(snapshot);
  std::vector<Eigen::Vector3f> out(m.normals.size() / 3);
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = Eigen::Vector3f(m.normals[3 * i], m.normals[3 * i + 1], m.normals[3 * i + 2]);
  return out;
}

Frame Renderer::render_fluoro(const RenderSnapshot& s, const FluoroSettings& fs) {
  Impl& m = *impl_;
  validate_carm(s.carm);
  m.context.make_current();
  m.ensure_background(s.carm, fs.mu_water_per_m, fs.background_async);
  m.fluoro_background_shown = m.have_background && !m.ct->voxels.empty();
  m.upload_wall(s);
  const double level = s.contrast_on ? std::clamp(s.contrast_level, 0.0, 1.0) : 0.0;
  const bool contrast = level * fs.mu_contrast_per_m > 0.0;
  // Without contrast the vessel does not show: no pass. With contrast the chord
  // layer is redrawn only when the wall or the geometry changed since it was drawn.
  // When only the wall moved, only the pixels the changed facets project to
  // (before and after) are redrawn: the rest of the layer is still exact.
  if (contrast && !(m.thickness_valid && m.thickness_wall_version == m.wall_version &&
                    same_projection(m.thickness_carm, s.carm))) {
    if (m.thickness_valid && same_projection(m.thickness_carm, s.carm) && !m.dirty.isEmpty())
      m.thickness_pass(s.carm, &m.dirty);
    else
      m.thickness_pass(s.carm);
    m.thickness_valid = true;
    m.thickness_carm = s.carm;
    m.thickness_wall_version = m.wall_version;
    m.dirty.setEmpty();
  }
  m.wire_pass(s, fs);
  const int W = s.carm.pixels_u, H = s.carm.pixels_v;
  m.fluoro_rt.ensure(W, H, GL_RGBA8, false);
  glBindFramebuffer(GL_FRAMEBUFFER, m.fluoro_rt.fbo);
  glViewport(0, 0, W, H);
  glDisable(GL_BLEND);
  glDisable(GL_DEPTH_TEST);
  glUseProgram(m.composite_prog);
  glBindTextureUnit(0, m.background_tex);
  m.thickness_rt.ensure(W, H, GL_R32F, false);  // bound even when skipped (the shader does not read it then)
  glBindTextureUnit(1, m.thickness_rt.tex);
  glBindTextureUnit(2, m.wire_rt.tex);
  glUniform1i(uniform(m.composite_prog, "background"), 0);
  glUniform1i(uniform(m.composite_prog, "thickness"), 1);
  glUniform1i(uniform(m.composite_prog, "wire"), 2);
  glUniform1f(uniform(m.composite_prog, "contrast_mu"), static_cast<float>(level * fs.mu_contrast_per_m));
  glUniform1f(uniform(m.composite_prog, "photons"), static_cast<float>(std::max(0.0, fs.photons_per_pixel)));
  const std::uint64_t seed = splitmix64(fs.noise_seed ^ splitmix64(s.frame_index));
  glUniform2ui(uniform(m.composite_prog, "seed"), static_cast<GLuint>(seed & 0xFFFFFFFFu), static_cast<GLuint>(seed >> 32));
  double lo = fs.window_low, hi = fs.window_high;
  if (!(lo < hi)) {
    const double span = std::max(0.5, static_cast<double>(m.background_max - m.background_min));
    lo = m.background_min - 0.05 * span;
    hi = m.background_max + 0.5 * span;  // headroom: contrast and wire stay below black
  }
  glUniform2f(uniform(m.composite_prog, "window"), static_cast<float>(lo), static_cast<float>(hi));
  glUniform1i(uniform(m.composite_prog, "height"), H);
  glBindVertexArray(m.empty_vao);
  glDrawArrays(GL_TRIANGLES, 0, 3);
  Frame f = read_rgba_top_down(W, H);
  if (glGetError() != GL_NO_ERROR) throw RenderError("render_fluoro: GL error");
  if (fs.hud) {
    char angles[96];
    const double a = s.carm.primary_rad * 180.0 / kPi, b = s.carm.secondary_rad * 180.0 / kPi;
    std::snprintf(angles, sizeof angles, "%s %.0f %s %.0f%s", a >= 0 ? "LAO" : "RAO", std::abs(a), b >= 0 ? "CRA" : "CAU",
                  std::abs(b), level > 0 ? "  CONTRAST" : "");
    draw_hud(f, s, fs.hud_scale, angles);
  }
  return f;
}

Frame Renderer::render_3d(const RenderSnapshot& s, const OrbitCamera& cam, const View3dSettings& vs) {
  Impl& m = *impl_;
  if (cam.width < 1 || cam.height < 1 || cam.width > 8192 || cam.height > 8192)
    throw InputError("OrbitCamera.width/height", std::to_string(cam.width) + "x" + std::to_string(cam.height),
                     "1..8192 pixels each");
  if (!(cam.distance_m > 0) || !(cam.fov_y_rad > 0 && cam.fov_y_rad < kPi) || !cam.target.allFinite())
    throw InputError("OrbitCamera", "distance " + std::to_string(cam.distance_m) + ", fov " + std::to_string(cam.fov_y_rad),
                     "distance > 0, 0 < fov_y < pi, a finite target");
  m.context.make_current();
  m.upload_wall(s);
  const Scene& sc = *m.scene;
  // Opaque geometry: wire tube, contacts with force arrows, target.
  LitMesh lit;
  if (s.wire_nodes.size() >= 2) {
    std::vector<double> radius(s.wire_nodes.size());
    std::vector<std::array<float, 3>> colors(s.wire_nodes.size());
    std::vector<double> halo(s.wire_nodes.size(), vs.grade_halo_m);
    for (std::size_t i = 0; i < s.wire_nodes.size(); ++i) {
      const bool tip = static_cast<int>(s.wire_nodes.size() - i) <= s.radiopaque_tip_nodes;
      radius[i] = s.wire_radius_m * vs.wire_display_scale * (tip ? 1.3 : 1.0);
      if (sc.lookup) {
        const auto near = sc.lookup->nearest(s.wire_nodes[i]);
        colors[i] = grade_color(anatomy::grade(sc.weights, near.distance, near.radius, near.curvature));  // eq. 4
        halo[i] += near.radius;  // reach the whole cross-section around the node
      } else {
        colors[i] = {0.85f, 0.85f, 0.85f};
      }
    }
    add_tube(lit, s.wire_nodes, radius, colors);
    m.tint_wall(s.wire_nodes, colors, halo, sc.lookup != nullptr);
  } else {
    m.tint_wall({}, {}, {}, false);
  }
  for (const auto& c : s.contacts) {
    add_sphere(lit, c.point, vs.contact_radius_m, {1.0f, 0.35f, 0.1f});
    add_arrow(lit, c.point, c.force, c.force.norm() * vs.force_arrow_m_per_n, 0.25 * vs.contact_radius_m,
              {1.0f, 0.95f, 0.3f});
  }
  if (s.target_radius_m > 0) add_sphere(lit, s.target, s.target_radius_m, {0.2f, 0.7f, 1.0f});

  m.view_rt.ensure(cam.width, cam.height, GL_RGBA8, true);
  glBindFramebuffer(GL_FRAMEBUFFER, m.view_rt.fbo);
  glViewport(0, 0, cam.width, cam.height);
  const float bg[4] = {0.07f, 0.08f, 0.11f, 1.0f};
  glClearBufferfv(GL_COLOR, 0, bg);
  const float depth_one = 1.0f;
  glClearBufferfv(GL_DEPTH, 0, &depth_one);
  const double ce = std::cos(cam.elevation_rad), se = std::sin(cam.elevation_rad);
  const Vec3 eye = cam.target + cam.distance_m * Vec3(ce * std::sin(cam.azimuth_rad), -ce * std::cos(cam.azimuth_rad), se);
  // Clip y negated: the colour target holds the image top row first
  // (read_rgba_top_down); the mirror turns counter-clockwise front faces
  // clockwise in window space (glFrontFace below).
  const Eigen::Matrix4d mvp = Eigen::Vector4d(1.0, -1.0, 1.0, 1.0).asDiagonal() *
                              perspective(cam.fov_y_rad, static_cast<double>(cam.width) / cam.height,
                                          0.01 * cam.distance_m, 10.0 * cam.distance_m) *
                              look_at(eye, cam.target, Vec3::UnitZ());
  glUseProgram(m.lit_prog);
  set_mat4(m.lit_prog, "mvp", mvp);
  glUniform3f(uniform(m.lit_prog, "eye"), static_cast<float>(eye.x()), static_cast<float>(eye.y()),
              static_cast<float>(eye.z()));
  glEnable(GL_DEPTH_TEST);
  glDepthFunc(GL_LESS);
  glDepthMask(GL_TRUE);
  glDisable(GL_BLEND);
  glDisable(GL_CULL_FACE);
  glUniform1f(uniform(m.lit_prog, "alpha_scale"), 1.0f);
  if (lit.count() > 0) {
    glNamedBufferData(m.lit_vbo, static_cast<GLsizeiptr>(lit.data.size() * 4), lit.data.data(), GL_STREAM_DRAW);
    glBindVertexArray(m.lit_vao);
    glDrawArrays(GL_TRIANGLES, 0, static_cast<GLsizei>(lit.count()));
  }
  // The lumen, semi-transparent: far side (back faces) then near side (front faces), no depth write.
  glEnable(GL_BLEND);
  glBlendFuncSeparate(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA, GL_ONE, GL_ONE_MINUS_SRC_ALPHA);
  glDepthMask(GL_FALSE);
  glEnable(GL_CULL_FACE);
  glUniform1f(uniform(m.lit_prog, "alpha_scale"), static_cast<float>(std::clamp(vs.vessel_alpha, 0.0, 1.0)));
  // Level of detail: the coarse lumen when its geometric error spans at most
  // lod_max_error_px pixels at the lumen's nearest depth (f = height / (2
  // tan(fov/2)) px per unit of depth; a length δ at depth z spans f δ / z px).
  // The nearest depth of the lumen's bounding sphere (centre c, radius ρ) is
  // (c − eye)·forward − ρ: the orbit distance − ρ when the camera orbits c. A
  // camera at or inside that depth gets the full lumen. (The wall's dents, a
  // few mm, are not in ρ.)
  const Vec3 forward = (cam.target - eye).normalized();
  const double nearest_m = (m.lumen_centre - eye).dot(forward) - m.lumen_radius;
  // The coarsest level whose error qualifies.
  int level = 0;
  if (vs.lod_max_error_px > 0 && nearest_m > 0)
    for (std::size_t k = 0; k < m.lods.size(); ++k)
      if (m.lods[k].error_m * (0.5 * cam.height / std::tan(0.5 * cam.fov_y_rad)) / nearest_m <= vs.lod_max_error_px)
        level = static_cast<int>(k) + 1;
  glBindVertexArray(level > 0 ? m.lods[static_cast<std::size_t>(level - 1)].vao : m.lumen_vao);
  const std::size_t facets =
      level > 0 ? m.lods[static_cast<std::size_t>(level - 1)].mesh->facets.size() : sc.lumen.facets.size();
  glFrontFace(GL_CW);  // the mirrored clip y (above)
  for (GLenum cull : {GL_FRONT, GL_BACK}) {
    glCullFace(cull);
    glDrawElements(GL_TRIANGLES, static_cast<GLsizei>(facets * 3), GL_UNSIGNED_INT, nullptr);
  }
  glFrontFace(GL_CCW);
  m.last_3d_level = level;
  glDisable(GL_CULL_FACE);
  glDepthMask(GL_TRUE);
  glDisable(GL_BLEND);
  Frame f = read_rgba_top_down(cam.width, cam.height);
  if (glGetError() != GL_NO_ERROR) throw RenderError("render_3d: GL error");
  if (vs.hud) draw_hud(f, s, vs.hud_scale, "3D");
  return f;
}

}  // namespace endo::render
