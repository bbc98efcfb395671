// The headless renderer: synthetic fluoroscopy and a 3D view of a snapshot
// (issue 5). What the trainee sees; the visual thread (trainer/) calls it.
//
// Layering: reads a RenderSnapshot (plain data the haptic thread publishes
// through its triple buffer) and a static Scene built once from the anatomy;
// never the live State, nothing from haptics/ or trainer/.
//
// GL: EGL without a window system (EGL_PLATFORM_SURFACELESS_MESA through
// eglGetPlatformDisplay, or EGL_EXT_platform_device), an OpenGL 4.5 core
// context, framebuffer objects and glReadPixels. Core functions are called
// directly through GLVND's libOpenGL (GL_GLEXT_PROTOTYPES + <GL/glcorearb.h>);
// no loader. On this machine that is Mesa llvmpipe. Mesa's llvmpipe starts one
// rasteriser thread per core unless LP_NUM_THREADS says otherwise, read when
// the driver loads (inside the first EGL call). A program with other threads
// calls set_llvmpipe_threads_env at the top of main, before any thread exists
// (setenv is not safe while another thread may read the environment);
// GlContext then finds it set and only reads it. Single-threaded programs
// (tests, benches) may rely on GlContext setting it when it is unset.
//
// Threads: a Renderer owns one GL context and makes it current on the calling
// thread in every call; use one Renderer from one thread at a time (the visual
// thread). Renderer calls allocate and may throw; they are never called from
// the 1 ms step.
//
// Fluoroscopy model (per pixel, along the ray from the focal spot S to the
// pixel centre on the detector; Beer–Lambert, I = I0 exp(−∫μ dl)):
//   L = L_ct + level·μ_contrast·t_vessel + L_wire
//   L_ct      background: ∫ μ_water (1 + HU/1000)⁺ dl through the CT volume
//             (HU → μ: the definition of the Hounsfield unit, μ_air ≈ 0),
//             trilinear samples every min(spacing), computed on the CPU once
//             per C-arm geometry and cached (lumen voxels are replaced by
//             blood, so the CTA's own contrast does not show). No CT (an
//             empty volume): L_ct = 0 everywhere and the automatic window is
//             [−0.025, 0.25], so the image is a uniform light grey (232/255
//             without noise) on which only wire and contrast show;
//   t_vessel  length of the ray inside the (deformed) lumen: one additive
//             pass over every lumen facet writing +|P−S| on facets where the
//             ray leaves the lumen and −|P−S| where it enters (closed mesh:
//             Σ exits − Σ entries = chord length inside); drawn only with
//             contrast, kept while the wall and the C-arm stay, and when only
//             the wall moved redrawn inside the scissored projection of the
//             changed facets (the same pixels as a full redraw);
//   L_wire    the wire as a cylinder of radius r: 2 μ_wire √(r² − s²) at
//             distance s from its projected axis (max over segments, round
//             caps at the nodes, so a wire along the beam is a dot); a wire
//             thinner than min_wire_half_width_px is drawn that wide with its
//             attenuation scaled down to keep the line integral; the last
//             radiopaque_tip_nodes nodes use μ_tip and tip_width_scale.
//   Quantum noise: N = N0 e^{−L} + √(N0 e^{−L}) g (the Gaussian limit of
//   Poisson counts), g from a hash of (pixel, noise_seed, frame_index) —
//   deterministic, so a snapshot renders the same pixels. Display: grey =
//   (hi − L̂)/(hi − lo) with L̂ = −ln(N/N0), dark where attenuating (the usual
//   fluoroscopy look: bone and contrast dark).
//
// 3D view: opaque wire tube (nodes coloured by their grade, seed 0 eq. 4 via
// the scene's CenterlineLookup), contact points as spheres with force arrows,
// the target sphere, then the lumen semi-transparent (back faces, then front
// faces, no depth write); orbit camera. Levels of detail: from afar the lumen
// is drawn from the coarsest of Scene::lumen_lod (vertex clustering in cubes
// of 1.75 mean edges, ~1/3 of the facets) and Scene::lumen_lod_far (2.5 mean
// edges, ~1/6) whose measured geometric error spans
// ≤ View3dSettings::lod_max_error_px at the lumen's nearest depth (that of its
// bounding sphere: the orbit distance minus the sphere's radius when the
// camera orbits its centre); each coarse vertex takes the dent, deformed normal
// and grade colour of its nearest lumen vertex, so the halo and the dent show
// on it too (to the cluster size). The session's 640 × 480 view of the renal
// lumen from 0.4 m gets the far level (0.37 mm → 0.88 px): the 3D view costs
// per facet (two passes of ~2-pixel triangles on llvmpipe), not per pixel. Lighting is evaluated per vertex
// (two-sided Lambert + Blinn–Phong headlight). The deformed wall: each
// snapshot's displacements (duplicates summed) move their vertices, and the
// angle-weighted normals of the displaced vertices and their 1-ring are
// recomputed, so the lighting follows the dent; only changed vertices are
// uploaded, and nothing when the wall is the previous snapshot's.
//
// Wall colouring (what an instructor wants to see): a point on the wall is
// always "dangerous" by eq. 4 (d ≈ r_p), and a static colouring by the
// curvature weights is uniform for the weights scenarios use, so neither says
// anything. The wall shows the live grade instead: every lumen vertex within
// r_p + grade_halo_m of a wire node (r_p the radius at the node's nearest
// centerline point) takes the grade colour of its nearest node
// (safe green, warning amber, dangerous red, outside magenta), fading to the
// neutral wall colour as 1 − (distance/reach)²; the rest of the vessel stays neutral. The
// instructor sees at a glance where along the vessel the wire is, and in which
// zone; the HUD prints the tip's grade from the snapshot.
//
// HUD: both views print feedback force, tip grade, elapsed time and
// fluoroscopy time with the built-in 5×7 bitmap font (font.h), on the CPU
// after read-back.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "engine/anatomy/centerline_graph.h"
#include "engine/anatomy/centerline_lookup.h"
#include "engine/anatomy/grading.h"
#include "engine/anatomy/image.h"
#include "engine/anatomy/mesh.h"
#include "engine/render/carm.h"
#include "engine/render/frame.h"

namespace endo::render {

// EGL or GL failed (no display, no config, no context, a shader that does not
// compile, an incomplete framebuffer). The message names the call and the EGL
// error (e.g. "eglInitialize: EGL_NOT_INITIALIZED").
class RenderError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class EglPlatform {
  Surfaceless,  // EGL_PLATFORM_SURFACELESS_MESA (Mesa; llvmpipe or the GPU driver)
  Device,       // EGL_EXT_platform_device, the device_index-th of eglQueryDevicesEXT
};

struct ContextParams {
  EglPlatform platform = EglPlatform::Surfaceless;
  int device_index = 0;       // for EglPlatform::Device
  // LP_NUM_THREADS for Mesa's llvmpipe: when the environment does not have it,
  // GlContext sets it (set_llvmpipe_threads_env) before its first EGL call —
  // safe only while no other thread runs, so multi-threaded programs set it at
  // the top of main; 0 leaves the environment alone (llvmpipe then uses one
  // thread per core).
  int llvmpipe_threads = 1;
};

// Sets LP_NUM_THREADS=threads unless the environment already has it (the
// user's setting wins); threads ≤ 0 does nothing. Call it before any thread
// starts (setenv(3) is not thread-safe): endotrainer's main does.
void set_llvmpipe_threads_env(int threads);

// A headless OpenGL 4.5 core context (no surface: render into FBOs).
class GlContext {
 public:
  explicit GlContext(const ContextParams& params = {});  // throws RenderError
  ~GlContext();
  GlContext(const GlContext&) = delete;
  GlContext& operator=(const GlContext&) = delete;
  void make_current() const;    // on the calling thread; throws RenderError
  std::string renderer() const; // GL_RENDERER, e.g. "llvmpipe (LLVM 14.0.6, 256 bits)"
 private:
  void* display_ = nullptr;
  void* context_ = nullptr;
};

// ---------------------------------------------------------------------------
// What the haptic thread publishes (plain data, copyable).

struct ContactMarker {
  Vec3 point = Vec3::Zero();  // m, LPS (the SSP on the wall)
  Vec3 force = Vec3::Zero();  // N, force of the wall on the wire
};

struct WallDisplacement {
  int vertex = 0;                    // index into Scene::lumen.vertices (repeats are summed)
  Vec3 displacement = Vec3::Zero();  // m
};

struct RenderSnapshot {
  std::uint64_t frame_index = 0;  // step counter; seeds the quantum noise
  double time_s = 0.0;            // elapsed simulation time
  std::vector<Vec3> wire_nodes;   // m, LPS, proximal → distal
  double wire_radius_m = 0.45e-3;
  int radiopaque_tip_nodes = 0;   // the last nodes (distal) are the radiopaque tip
  std::vector<WallDisplacement> wall;  // deformed wall (sparse)
  std::vector<ContactMarker> contacts;
  Vec3 target = Vec3::Zero();
  double target_radius_m = 0.0;   // 0: no target shown
  anatomy::Grade tip_grade = anatomy::Grade::Safe;
  double feedback_force_n = 0.0;
  double fluoro_time_s = 0.0;
  bool contrast_on = false;
  double contrast_level = 1.0;    // [0, 1] fraction of full opacification
  CArm carm;                      // the C-arm command (angles, geometry, image size)
};

// ---------------------------------------------------------------------------
// The static scene, built once from the baked anatomy.

struct Scene {
  anatomy::TriangleMesh lumen;          // m, LPS, closed, outward normals
  std::vector<Vec3> lumen_normals;      // angle-weighted vertex normals
  // The 3D view's level of detail for a far camera (render.h, "3D view"): the
  // lumen's vertices clustered in cubes of kLodCellEdges mean edges (about a
  // third of the facets), and its geometric error: the largest distance of a
  // lumen vertex from it (m); empty (and 0) for a lumen of fewer than
  // kLodMinFacets facets.
  anatomy::TriangleMesh lumen_lod;
  double lumen_lod_error_m = 0.0;
  // A coarser level for farther cameras or smaller images: cubes of
  // kLodFarCellEdges mean edges (about a sixth of the facets), its error
  // measured the same way; empty with lumen_lod.
  anatomy::TriangleMesh lumen_lod_far;
  double lumen_lod_far_error_m = 0.0;
  anatomy::Volume ct;                   // HU with the lumen set to blood; may be empty
  anatomy::GradingWeights weights;
  std::shared_ptr<const anatomy::CenterlineLookup> lookup;  // nullptr: no grading colours
};

inline constexpr std::size_t kLodMinFacets = 20000;
inline constexpr double kLodCellEdges = 1.75;
inline constexpr double kLodFarCellEdges = 2.5;

// The CT with the voxels of `lumen_mask` (same size, or empty: none) set to
// `blood_hu`, for the fluoroscopy background. Throws endo::InputError for a
// volume whose voxel count is not its geometry's or a mask of another size.
anatomy::Volume blood_filled_ct(anatomy::Volume ct, const anatomy::Mask& lumen_mask, double blood_hu = 40.0);

// Builds the scene. `lumen_mask` (same geometry as `ct`, or empty) marks the
// voxels whose HU are replaced by `blood_hu` for the fluoroscopy background.
// An empty centerline graph gives no lookup (wire and wall drawn without grades).
// Throws endo::InputError for an empty or non-finite mesh, a mask whose
// geometry differs from the CT's, or weights that validate_grading_weights
// rejects.
Scene make_scene(anatomy::TriangleMesh lumen, anatomy::Volume ct, const anatomy::Mask& lumen_mask,
                 const anatomy::CenterlineGraph& centerline, const anatomy::GradingWeights& weights,
                 double blood_hu = 40.0);

// ---------------------------------------------------------------------------
// View settings (rendering parameters; the commands live in the snapshot).

struct FluoroSettings {
  // Linear attenuation coefficients, 1/m, at an effective energy of ~60 keV
  // (NIST XCOM: water 0.206 cm²/g → ~20/m; iron ~1.2 cm²/g × 7.9 g/cm³ → ~950/m;
  // iodine ~10 cm²/g × 50 mg I/mL undiluted bolus → ~50/m excess over blood;
  // platinum/tungsten coil tips several times iron).
  double mu_water_per_m = 20.0;
  double mu_contrast_per_m = 50.0;  // excess over blood at contrast_level 1
  double mu_wire_per_m = 1000.0;
  double mu_tip_per_m = 4000.0;
  double tip_width_scale = 1.5;     // the radiopaque coil is drawn thicker
  double min_wire_half_width_px = 0.75;
  double photons_per_pixel = 4000.0;  // N0; 0 switches the noise off
  std::uint64_t noise_seed = 1;
  // Display window on the line integral L; lo ≥ hi picks it from the
  // background: with [a, b] the range of L_ct over the rays that cross the CT
  // (L_ct > 0) and s = max(b − a, 0.5): [a − 0.05 s, b + 0.5 s] (headroom so
  // contrast and wire over bone stay short of black).
  double window_low = 0.0;
  double window_high = 0.0;
  bool hud = true;
  int hud_scale = 0;  // glyph pixel size; 0: 1 + height/384
  // A new C-arm geometry's background (a CPU ray march, ~1 s at 1024 × 768):
  // false computes it inside render_fluoro (the frame waits); true computes it
  // on a worker thread and the frames meanwhile show the previous background
  // (or none when the image size changed), so the frame loop never stalls.
  bool background_async = false;
};

// Orbit camera around `target`: azimuth about +z (superior) from the anterior
// (−y) towards the patient's left (+x), elevation towards +z.
//   eye = target + distance (cos e sin a, −cos e cos a, sin e), up = +z.
// At 0/0 it looks from the front like the AP fluoroscopy (patient left on the
// image right).
struct OrbitCamera {
  Vec3 target = Vec3::Zero();
  double azimuth_rad = 0.0;
  double elevation_rad = 0.0;
  double distance_m = 0.4;
  double fov_y_rad = 0.7;
  int width = 640;
  int height = 480;
};

struct View3dSettings {
  double vessel_alpha = 0.35;
  double wire_display_scale = 2.0;  // the tube's radius × this (sub-pixel wires otherwise)
  double force_arrow_m_per_n = 0.02;
  double contact_radius_m = 1.0e-3;
  double grade_halo_m = 4.0e-3;     // wall vertices within r_p + this of a wire node show its grade
  // Level of detail: the lumen is drawn from the coarsest level of detail
  // whose geometric error, seen at the lumen's nearest depth, spans at most
  // this many pixels (0: always the full lumen).
  double lod_max_error_px = 1.0;
  bool hud = true;
  int hud_scale = 0;
};

// ---------------------------------------------------------------------------

class Renderer {
 public:
  // Creates its GL context and uploads the scene. Throws RenderError.
  explicit Renderer(std::shared_ptr<const Scene> scene, const ContextParams& context = {});
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // Synthetic fluoroscopy of the snapshot at snapshot.carm (image size
  // carm.pixels_u × carm.pixels_v). Throws InputError for a bad C-arm or
  // snapshot (non-finite nodes, wall vertex index out of range).
  Frame render_fluoro(const RenderSnapshot& snapshot, const FluoroSettings& settings);
  // The 3D view.
  Frame render_3d(const RenderSnapshot& snapshot, const OrbitCamera& camera, const View3dSettings& settings);

  // Layers of the fluoroscopy, row 0 at the top, for tests and inspection:
  // the CPU background line integral L_ct (cached per geometry) and the
  // vessel chord length t_vessel (m) of the snapshot's deformed lumen.
  // (synchronous: computed now if not cached).
  const std::vector<float>& background_line_integral(const CArm& carm, double mu_water_per_m);
  // An asynchronous background (background_async) was requested and is not
  // shown yet; ready: it is computed, and the next render_fluoro shows it.
  bool background_pending() const;
  // Replaces the fluoroscopy's CT volume (HU, the lumen already blood:
  // blood_filled_ct); the background is recomputed for the next frame (with
  // background_async the current one shows until it is ready). Throws
  // InputError for a null or inconsistent volume.
  void set_ct(std::shared_ptr<const anatomy::Volume> ct);
  // Whether the last render_3d drew the lumen from a level of detail, and
  // which: 0 the full lumen, 1 Scene::lumen_lod, 2 Scene::lumen_lod_far.
  bool last_3d_used_lod() const;
  int last_3d_lod_level() const;
  bool background_ready() const;
  // The last render_fluoro showed a CT background (a non-empty CT whose
  // projection for that geometry was installed).
  bool background_shown() const;
  std::vector<float> vessel_thickness(const RenderSnapshot& snapshot);
  // The lumen vertex normals the 3D view lights the snapshot's deformed wall
  // with (rest normals except around the dent, see upload_wall in renderer.cpp).
  std::vector<Eigen::Vector3f> deformed_normals(const RenderSnapshot& snapshot);

  std::string gl_renderer() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The CPU ray march behind background_line_integral (no GL): row-major,
// pixels_u × pixels_v, row 0 at the top. An empty volume gives zeros. When
// `cancel` becomes true the march stops between rows (the rest left zero).
std::vector<float> ct_line_integrals(const anatomy::Volume& ct_hu, const CArm& carm, double mu_water_per_m,
                                     const std::atomic<bool>* cancel = nullptr);

}  // namespace endo::render
