// Headless EGL context (surfaceless Mesa or EGL_EXT_platform_device), OpenGL 4.5 core.
#include <EGL/egl.h>
#include <EGL/eglext.h>
#define GL_GLEXT_PROTOTYPES 1
#include <GL/glcorearb.h>

#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "engine/render/render.h"

namespace endo::render {

namespace {

const char* egl_error_name(EGLint e) {
  switch (e) {
    case EGL_SUCCESS: return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED: return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS: return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC: return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE: return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONFIG: return "EGL_BAD_CONFIG";
    case EGL_BAD_CONTEXT: return "EGL_BAD_CONTEXT";
    case EGL_BAD_CURRENT_SURFACE: return "EGL_BAD_CURRENT_SURFACE";
    case EGL_BAD_DISPLAY: return "EGL_BAD_DISPLAY";
    case EGL_BAD_MATCH: return "EGL_BAD_MATCH";
    case EGL_BAD_NATIVE_PIXMAP: return "EGL_BAD_NATIVE_PIXMAP";
    case EGL_BAD_NATIVE_WINDOW: return "EGL_BAD_NATIVE_WINDOW";
    case EGL_BAD_PARAMETER: return "EGL_BAD_PARAMETER";
    case EGL_BAD_SURFACE: return "EGL_BAD_SURFACE";
    case EGL_CONTEXT_LOST: return "EGL_CONTEXT_LOST";
    default: return "unknown EGL error";
  }
}

[[noreturn]] void egl_fail(const std::string& call, const std::string& detail = "") {
  const EGLint e = eglGetError();
  throw RenderError(call + ": " + egl_error_name(e) + (detail.empty() ? "" : " (" + detail + ")"));
}

bool has_extension(const char* list, const char* name) {
  if (!list) return false;
  const std::size_t n = std::strlen(name);
  for (const char* p = std::strstr(list, name); p; p = std::strstr(p + 1, name))
    if ((p == list || p[-1] == ' ') && (p[n] == ' ' || p[n] == '\0')) return true;
  return false;
}

}  // namespace

void set_llvmpipe_threads_env(int threads) {
  if (threads > 0) setenv("LP_NUM_THREADS", std::to_string(threads).c_str(), 0);
}

GlContext::GlContext(const ContextParams& params) {
  // Mesa reads LP_NUM_THREADS when llvmpipe initialises, i.e. inside the first
  // EGL call. Already set (by main, before its threads, or by the user): only
  // read here; unset: set now (the single-threaded case, render.h).
  if (params.llvmpipe_threads > 0 && !std::getenv("LP_NUM_THREADS")) set_llvmpipe_threads_env(params.llvmpipe_threads);

  const char* client_ext = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  EGLDisplay display = EGL_NO_DISPLAY;
  if (params.platform == EglPlatform::Surfaceless) {
    if (!has_extension(client_ext, "EGL_MESA_platform_surfaceless"))
      throw RenderError("eglQueryString: EGL_MESA_platform_surfaceless missing from the client extensions");
    display = eglGetPlatformDisplay(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    if (display == EGL_NO_DISPLAY) egl_fail("eglGetPlatformDisplay(EGL_PLATFORM_SURFACELESS_MESA)");
  } else {
    if (!has_extension(client_ext, "EGL_EXT_platform_device") ||
        !(has_extension(client_ext, "EGL_EXT_device_enumeration") || has_extension(client_ext, "EGL_EXT_device_base")))
      throw RenderError("eglQueryString: EGL_EXT_platform_device / EGL_EXT_device_enumeration not available");
    auto query_devices = reinterpret_cast<PFNEGLQUERYDEVICESEXTPROC>(eglGetProcAddress("eglQueryDevicesEXT"));
    if (!query_devices) throw RenderError("eglGetProcAddress(eglQueryDevicesEXT): not found");
    EGLint count = 0;
    if (!query_devices(0, nullptr, &count)) egl_fail("eglQueryDevicesEXT");
    std::vector<EGLDeviceEXT> devices(static_cast<std::size_t>(count > 0 ? count : 0));
    if (count > 0 && !query_devices(count, devices.data(), &count)) egl_fail("eglQueryDevicesEXT");
    if (params.device_index < 0 || params.device_index >= count)
      throw RenderError("eglQueryDevicesEXT: no EGL device " + std::to_string(params.device_index) + " (" +
                        std::to_string(count) + " device(s) found)");
    display = eglGetPlatformDisplay(EGL_PLATFORM_DEVICE_EXT, devices[static_cast<std::size_t>(params.device_index)],
                                    nullptr);
    if (display == EGL_NO_DISPLAY) egl_fail("eglGetPlatformDisplay(EGL_PLATFORM_DEVICE_EXT)");
  }
  EGLint major = 0, minor = 0;
  if (!eglInitialize(display, &major, &minor)) egl_fail("eglInitialize");
  if (!eglBindAPI(EGL_OPENGL_API)) egl_fail("eglBindAPI(EGL_OPENGL_API)");
  const EGLint config_attribs[] = {EGL_SURFACE_TYPE, EGL_PBUFFER_BIT, EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
  EGLConfig config = nullptr;
  EGLint configs = 0;
  if (!eglChooseConfig(display, config_attribs, &config, 1, &configs)) egl_fail("eglChooseConfig");
  if (configs < 1) throw RenderError("eglChooseConfig: no config with EGL_OPENGL_BIT");
  const EGLint context_attribs[] = {EGL_CONTEXT_MAJOR_VERSION, 4, EGL_CONTEXT_MINOR_VERSION, 5,
                                    EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
  EGLContext context = eglCreateContext(display, config, EGL_NO_CONTEXT, context_attribs);
  if (context == EGL_NO_CONTEXT) egl_fail("eglCreateContext(OpenGL 4.5 core)");
  display_ = display;
  context_ = context;
  make_current();
}

GlContext::~GlContext() {
  // eglTerminate is not called: the display is shared by every context of the
  // process (eglGetPlatformDisplay returns the same handle), so terminating it
  // would break other renderers.
  if (eglGetCurrentContext() == static_cast<EGLContext>(context_))
    eglMakeCurrent(static_cast<EGLDisplay>(display_), EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
  eglDestroyContext(static_cast<EGLDisplay>(display_), static_cast<EGLContext>(context_));
}

void GlContext::make_current() const {
  if (eglGetCurrentContext() == static_cast<EGLContext>(context_)) return;
  if (!eglMakeCurrent(static_cast<EGLDisplay>(display_), EGL_NO_SURFACE, EGL_NO_SURFACE,
                      static_cast<EGLContext>(context_)))
    egl_fail("eglMakeCurrent");
}

std::string GlContext::renderer() const {
  make_current();
  const GLubyte* s = glGetString(GL_RENDERER);
  return s ? reinterpret_cast<const char*>(s) : "";
}

}  // namespace endo::render
