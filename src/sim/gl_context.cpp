// Headless GL: EGL on Mesa's surfaceless platform (no X, no GPU needed), OSMesa when EGL is unavailable.
#include "memoryvam/sim/gl_context.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/osmesa.h>

#include <cstring>
#include <vector>

#include "memoryvam/core/error.h"

namespace mvam::sim {

namespace {

constexpr const char* kGlFixHint =
    "apt-get install libegl-mesa0 libgl1-mesa-dri libosmesa6 (scripts/setup.sh does), or set "
    "EGL_PLATFORM=surfaceless / LIBGL_ALWAYS_SOFTWARE=1";

// GL_VENDOR etc. without linking libGL: the symbol comes from the backend's own loader.
using GetStringFn = const unsigned char* (*)(unsigned int);
constexpr unsigned int kGlVendor = 0x1F00, kGlRenderer = 0x1F01, kGlVersion = 0x1F02;

}  // namespace

struct GlContext::Impl {
  std::string backend;
  // EGL state.
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLContext egl_context = EGL_NO_CONTEXT;
  // OSMesa state; OSMesa needs a colour buffer even though MuJoCo renders into its own framebuffer object.
  OSMesaContext osmesa_context = nullptr;
  std::vector<unsigned char> osmesa_buffer;

  bool try_egl(std::string& why) {
    auto get_platform_display =
        reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(eglGetProcAddress("eglGetPlatformDisplayEXT"));
    if (!get_platform_display) {
      why = "EGL: eglGetPlatformDisplayEXT missing";
      return false;
    }
    display = get_platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
    if (display == EGL_NO_DISPLAY) {
      why = "EGL: no surfaceless Mesa display";
      return false;
    }
    EGLint major = 0, minor = 0;
    if (!eglInitialize(display, &major, &minor)) {
      why = "EGL: eglInitialize failed";
      display = EGL_NO_DISPLAY;
      return false;
    }
    // Surfaceless configs offer pbuffer surfaces only (the default EGL_WINDOW_BIT matches none).
    const EGLint config_attribs[] = {EGL_SURFACE_TYPE, EGL_PBUFFER_BIT, EGL_RED_SIZE,     8,
                                     EGL_GREEN_SIZE,   8,               EGL_BLUE_SIZE,    8,
                                     EGL_DEPTH_SIZE,   24,              EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT,
                                     EGL_NONE};
    EGLConfig config;
    EGLint num_configs = 0;
    if (!eglChooseConfig(display, config_attribs, &config, 1, &num_configs) || num_configs < 1) {
      why = "EGL: no RGB8/depth24 OpenGL pbuffer config";
      return false;
    }
    if (!eglBindAPI(EGL_OPENGL_API)) {
      why = "EGL: eglBindAPI(EGL_OPENGL_API) failed";
      return false;
    }
    // MuJoCo uses fixed-function GL: ask for a compatibility profile.
    const EGLint context_attribs[] = {EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_COMPATIBILITY_PROFILE_BIT,
                                      EGL_NONE};
    egl_context = eglCreateContext(display, config, EGL_NO_CONTEXT, context_attribs);
    if (egl_context == EGL_NO_CONTEXT) {
      why = "EGL: eglCreateContext failed";
      return false;
    }
    if (!eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, egl_context)) {
      why = "EGL: surfaceless eglMakeCurrent failed";
      eglDestroyContext(display, egl_context);
      egl_context = EGL_NO_CONTEXT;
      return false;
    }
    backend = "egl";
    return true;
  }

  bool try_osmesa(std::string& why) {
    const int attribs[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 24, OSMESA_STENCIL_BITS, 8,
                           OSMESA_PROFILE, OSMESA_COMPAT_PROFILE, 0};
    osmesa_context = OSMesaCreateContextAttribs(attribs, nullptr);
    if (!osmesa_context) {
      why = "OSMesa: OSMesaCreateContextAttribs failed";
      return false;
    }
    osmesa_buffer.assign(64 * 64 * 4, 0);
    if (!OSMesaMakeCurrent(osmesa_context, osmesa_buffer.data(), 0x1401 /*GL_UNSIGNED_BYTE*/, 64, 64)) {
      why = "OSMesa: OSMesaMakeCurrent failed";
      OSMesaDestroyContext(osmesa_context);
      osmesa_context = nullptr;
      return false;
    }
    backend = "osmesa";
    return true;
  }

  void make_current() {
    if (backend == "egl") {
      if (eglGetCurrentContext() != egl_context) eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, egl_context);
    } else if (OSMesaGetCurrentContext() != osmesa_context) {
      OSMesaMakeCurrent(osmesa_context, osmesa_buffer.data(), 0x1401, 64, 64);
    }
  }

  ~Impl() {
    if (egl_context != EGL_NO_CONTEXT) {
      if (eglGetCurrentContext() == egl_context) eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
      eglDestroyContext(display, egl_context);
    }
    // The display stays initialised: eglTerminate would invalidate other GlContexts sharing it.
    if (osmesa_context) OSMesaDestroyContext(osmesa_context);
  }
};

GlContext::GlContext(const std::string& backend) : impl_(std::make_unique<Impl>()) {
  if (!backend.empty() && backend != "egl" && backend != "osmesa")
    throw Error("gl backend '" + backend + "' is unknown; use \"egl\", \"osmesa\" or \"\" (auto)");
  std::string why_egl, why_osmesa;
  if ((backend.empty() || backend == "egl") && impl_->try_egl(why_egl)) return;
  if ((backend.empty() || backend == "osmesa") && impl_->try_osmesa(why_osmesa)) return;
  std::string why = why_egl;
  if (!why_osmesa.empty()) why += (why.empty() ? "" : "; ") + why_osmesa;
  throw Error("no headless OpenGL context (" + why + "); fix: " + kGlFixHint);
}

GlContext::~GlContext() = default;
GlContext::GlContext(GlContext&&) noexcept = default;
GlContext& GlContext::operator=(GlContext&&) noexcept = default;

void GlContext::make_current() { impl_->make_current(); }
const std::string& GlContext::backend() const { return impl_->backend; }

GlInfo probe_gl() {
  GlInfo info;
  try {
    GlContext gl;
    info.backend = gl.backend();
    GetStringFn get_string = nullptr;
    if (info.backend == "egl")
      get_string = reinterpret_cast<GetStringFn>(eglGetProcAddress("glGetString"));
    else
      get_string = reinterpret_cast<GetStringFn>(OSMesaGetProcAddress("glGetString"));
    auto text = [&](unsigned int what) {
      const unsigned char* s = get_string ? get_string(what) : nullptr;
      return s ? std::string(reinterpret_cast<const char*>(s)) : std::string("?");
    };
    info.vendor = text(kGlVendor);
    info.renderer = text(kGlRenderer);
    info.version = text(kGlVersion);
    // MuJoCo 2.2.2 loads GL through libGL's dispatch, which serves EGL contexts but not OSMesa's.
    info.ok = info.backend == "egl";
    if (!info.ok)
      info.error = std::string("only an OSMesa context could be made, and MuJoCo 2.2.2 cannot render through it; fix: ") +
                   kGlFixHint;
  } catch (const std::exception& e) {
    info.ok = false;
    info.error = e.what();
  }
  return info;
}

}  // namespace mvam::sim
