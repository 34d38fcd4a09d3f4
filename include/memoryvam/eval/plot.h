#pragma once
// PNG plots through PLplot's C API (pngcairo device, headless; falls back to the "png" device when the cairo
// driver is missing).
//
//   mvam::eval::LinePlot p;
//   p.title = "Cue Gate, bowl×3"; p.x_label = "step"; p.y_label = "q";
//   p.series.push_back({"q", steps, q});
//   p.hlines.push_back({0.5, "τ"});
//   mvam::eval::write_line_plot(p, "gate.png");            // 800×500 by default
//
//   mvam::eval::BarChart b{"Success by variant", "success (%)", {"none", "full"}, {5.0, 42.5}};
//   mvam::eval::write_bar_chart(b, "success.png");
//
// PLplot keeps global state, so every call runs under one process-wide lock in its own PLplot stream.
#include <string>
#include <vector>

namespace mvam::eval {

struct LineSeries {
  std::string name;
  std::vector<double> x, y;
};

struct HorizontalLine {
  double y = 0.0;
  std::string label;
};

struct LinePlot {
  std::string title, x_label, y_label;
  std::vector<LineSeries> series;
  /// Dashed horizontal reference lines (e.g. the gate threshold τ).
  std::vector<HorizontalLine> hlines;
  /// Vertical dashed marks at these x values (e.g. the true completion step t*).
  std::vector<double> vlines;
  /// Fixed y range when y_min < y_max; otherwise from the data.
  double y_min = 0.0, y_max = 0.0;
  int width = 800, height = 500;
};

struct BarChart {
  std::string title, y_label;
  std::vector<std::string> labels;
  std::vector<double> values;
  /// Fixed upper y limit when > 0 (e.g. 100 for percentages); otherwise 1.1 × the largest value.
  double y_max = 0.0;
  int width = 800, height = 500;
};

/// Writes a PNG (atomically: a temporary name, then rename). Throws mvam::Error on empty or mismatched data or when
/// no PNG device is available.
void write_line_plot(const LinePlot& plot, const std::string& path);
void write_bar_chart(const BarChart& chart, const std::string& path);

/// The PLplot device used for PNGs ("pngcairo" or "png"), or "" when neither is available.
std::string png_device();

/// Width and height from a PNG file's IHDR chunk; throws mvam::Error when the file is not a PNG.
struct PngSize {
  int width = 0, height = 0;
};
PngSize read_png_size(const std::string& path);

}  // namespace mvam::eval
