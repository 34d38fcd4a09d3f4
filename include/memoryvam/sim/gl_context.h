#pragma once
// Headless OpenGL for MuJoCo's renderer: EGL surfaceless (Mesa) first, OSMesa as the fallback.
//
//   mvam::sim::GlContext gl;          // throws mvam::Error with a fix hint when neither backend works
//   gl.make_current();                // before any mjr_* call on this thread
//
// MuJoCo needs a compatibility-profile context and loads GL functions itself, through libGL's dispatch: that works
// with EGL contexts, not with OSMesa ones (measured here: mjr_makeContext fails with "gladLoadGL error"), so the
// OSMesa fallback only serves the probe's report; Env throws a clear error when it is all there is.
#include <memory>
#include <string>

namespace mvam::sim {

/// What `probe_gl()` found: which backend made a context and what the driver reports.
struct GlInfo {
  bool ok = false;       ///< MuJoCo can render: an EGL context works (MuJoCo 2.2.2 cannot load GL via OSMesa)
  std::string backend;   ///< "egl" or "osmesa" (empty when !ok)
  std::string vendor;    ///< GL_VENDOR
  std::string renderer;  ///< GL_RENDERER, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string version;   ///< GL_VERSION
  std::string error;     ///< why no backend worked (empty when ok)
};

/// Creates a throw-away context, reads the driver strings, and reports; never throws (used by `memoryvam doctor`).
GlInfo probe_gl();

/// One headless GL context, owned RAII. Not copyable; movable. A context may be current on one thread at a time.
class GlContext {
 public:
  /// Tries EGL surfaceless, then OSMesa (or only `backend` when it is "egl" or "osmesa").
  explicit GlContext(const std::string& backend = "");
  ~GlContext();
  GlContext(GlContext&&) noexcept;
  GlContext& operator=(GlContext&&) noexcept;
  GlContext(const GlContext&) = delete;
  GlContext& operator=(const GlContext&) = delete;

  /// Makes this context current on the calling thread (cheap when it already is).
  void make_current();
  /// "egl" or "osmesa".
  const std::string& backend() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvam::sim
