#include "memoryvam/eval/plot.h"

#include <plplot.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <vector>

#include "memoryvam/core/error.h"

namespace mvam::eval {

namespace {

std::mutex& plplot_mutex() {
  static std::mutex m;
  return m;
}

// Distinct line colours from PLplot's default colour map 0 (1 = red, 3 = green, 9 = blue, ...).
const int kColours[] = {9, 1, 3, 8, 13, 12, 10, 4};

// Runs `draw` in a fresh PLplot stream writing `path`; renames a temporary into place on success.
template <typename F>
void with_stream(const std::string& path, int width, int height, F&& draw) {
  if (width < 16 || height < 16) throw Error(path + ": plot size must be at least 16×16 pixels");
  const std::string device = png_device();
  if (device.empty()) throw Error("plots need PLplot's pngcairo or png device; install plplot-driver-cairo");
  const std::string tmp = path + ".tmp." + std::to_string(::getpid()) + ".png";
  std::lock_guard<std::mutex> lock(plplot_mutex());
  PLINT old_stream = 0, stream = 0;
  plgstrm(&old_stream);
  plmkstrm(&stream);
  plsdev(device.c_str());
  plsfnam(tmp.c_str());
  plspage(0, 0, width, height, 0, 0);
  // White background, black axes.
  plscolbg(255, 255, 255);
  plscol0(15, 0, 0, 0);
  plinit();
  draw();
  plend1();
  plsstrm(old_stream);
  std::error_code ec;
  if (!std::filesystem::exists(tmp) || std::filesystem::file_size(tmp, ec) == 0) {
    std::filesystem::remove(tmp, ec);
    throw Error(path + ": PLplot wrote no image (device " + device + ")");
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp);
    throw Error(path + ": cannot move the plot into place (" + ec.message() + ")");
  }
}

}  // namespace

std::string png_device() {
  static const std::string device = [] {
    std::lock_guard<std::mutex> lock(plplot_mutex());
    // plgDevs fills caller-owned arrays; n is their capacity on input, the device count on output.
    std::vector<const char*> menu_buf(128), name_buf(128);
    const char** menus = menu_buf.data();
    const char** names = name_buf.data();
    int n = static_cast<int>(name_buf.size());
    plgDevs(&menus, &names, &n);
    std::string found;
    for (int i = 0; i < n; ++i)
      if (std::strcmp(names[i], "pngcairo") == 0) found = "pngcairo";
    if (found.empty())
      for (int i = 0; i < n; ++i)
        if (std::strcmp(names[i], "png") == 0) found = "png";
    return found;
  }();
  return device;
}

void write_line_plot(const LinePlot& p, const std::string& path) {
  if (p.series.empty()) throw Error(path + ": line plot has no series");
  double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  for (const auto& s : p.series) {
    if (s.x.size() != s.y.size() || s.x.empty())
      throw Error(path + ": series '" + s.name + "' needs equally many (≥ 1) x and y values");
    for (double v : s.x) x0 = std::min(x0, v), x1 = std::max(x1, v);
    for (double v : s.y) y0 = std::min(y0, v), y1 = std::max(y1, v);
  }
  for (const auto& h : p.hlines) y0 = std::min(y0, h.y), y1 = std::max(y1, h.y);
  if (p.y_min < p.y_max) y0 = p.y_min, y1 = p.y_max;
  if (x1 <= x0) x1 = x0 + 1;
  if (y1 <= y0) y1 = y0 + 1;
  const double pad = 0.05 * (y1 - y0);
  if (!(p.y_min < p.y_max)) y0 -= pad, y1 += pad;

  with_stream(path, p.width, p.height, [&] {
    plcol0(15);
    plenv(x0, x1, y0, y1, 0, 0);
    pllab(p.x_label.c_str(), p.y_label.c_str(), p.title.c_str());
    // Reference lines first, dashed grey, so the data draws on top.
    pllsty(2);
    plcol0(7);
    for (const auto& h : p.hlines) {
      PLFLT xs[2] = {x0, x1}, ys[2] = {h.y, h.y};
      plline(2, xs, ys);
      if (!h.label.empty()) plptex(x1 - 0.02 * (x1 - x0), h.y + 0.01 * (y1 - y0), 1, 0, 1, h.label.c_str());
    }
    for (double v : p.vlines) {
      PLFLT xs[2] = {v, v}, ys[2] = {y0, y1};
      plline(2, xs, ys);
    }
    pllsty(1);
    // Data series with a small legend in the top-left corner.
    for (size_t i = 0; i < p.series.size(); ++i) {
      const auto& s = p.series[i];
      plcol0(kColours[i % (sizeof(kColours) / sizeof(kColours[0]))]);
      plwidth(2.0);
      plline(static_cast<PLINT>(s.x.size()), const_cast<PLFLT*>(s.x.data()), const_cast<PLFLT*>(s.y.data()));
      plwidth(1.0);
      if (!s.name.empty()) plmtex("t", -1.5 - 1.3 * static_cast<double>(i), 0.02, 0.0, s.name.c_str());
    }
  });
}

void write_bar_chart(const BarChart& b, const std::string& path) {
  if (b.labels.empty() || b.labels.size() != b.values.size())
    throw Error(path + ": bar chart needs one value per label (≥ 1)");
  double vmax = 0, vmin = 0;
  for (double v : b.values) {
    if (!std::isfinite(v)) throw Error(path + ": bar chart values must be finite");
    vmax = std::max(vmax, v), vmin = std::min(vmin, v);
  }
  const double top = b.y_max > 0 ? b.y_max : (vmax > 0 ? 1.1 * vmax : 1.0);
  const double n = static_cast<double>(b.values.size());
  with_stream(path, b.width, b.height, [&] {
    plcol0(15);
    plenv(0, n, vmin < 0 ? 1.1 * vmin : 0.0, top, 0, -2);
    plbox("bc", 0, 0, "bcnstg", 0, 0);
    pllab("", b.y_label.c_str(), b.title.c_str());
    for (size_t i = 0; i < b.values.size(); ++i) {
      const double xl = static_cast<double>(i) + 0.15, xr = static_cast<double>(i) + 0.85, v = b.values[i];
      PLFLT xs[4] = {xl, xl, xr, xr}, ys[4] = {0, v, v, 0};
      plcol0(kColours[i % (sizeof(kColours) / sizeof(kColours[0]))]);
      plfill(4, xs, ys);
      plcol0(15);
      plline(4, xs, ys);
      char buf[32];
      std::snprintf(buf, sizeof(buf), "%.1f", v);
      plptex(0.5 * (xl + xr), v + 0.02 * top, 1, 0, 0.5, buf);
      plmtex("b", 1.5, (static_cast<double>(i) + 0.5) / n, 0.5, b.labels[i].c_str());
    }
  });
}

PngSize read_png_size(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  unsigned char h[24];
  if (!in.read(reinterpret_cast<char*>(h), 24)) throw Error(path + ": too short to be a PNG");
  static const unsigned char sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (std::memcmp(h, sig, 8) != 0 || std::memcmp(h + 12, "IHDR", 4) != 0) throw Error(path + ": not a PNG file");
  auto be32 = [&](int o) { return (h[o] << 24) | (h[o + 1] << 16) | (h[o + 2] << 8) | h[o + 3]; };
  return {be32(16), be32(20)};
}

}  // namespace mvam::eval
