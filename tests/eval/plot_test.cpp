#include "memoryvam/eval/plot.h"

#include <cmath>
#include <filesystem>
#include <fstream>

#include "memoryvam/core/error.h"
#include "support/fixture.h"

namespace mvam::eval {
namespace {

TEST(Plot, PngDeviceAvailableHeadless) { EXPECT_FALSE(png_device().empty()); }

TEST(Plot, LinePlotWritesPngOfRequestedSize) {
  test::TempDir dir;
  LinePlot p;
  p.title = "Cue Gate, bowl x3";
  p.x_label = "step";
  p.y_label = "q";
  LineSeries s{"q", {}, {}};
  for (int i = 0; i < 50; ++i) {
    s.x.push_back(i);
    s.y.push_back(1.0 / (1.0 + std::exp(-(i - 30) / 3.0)));
  }
  p.series.push_back(s);
  p.hlines.push_back({0.5, "tau"});
  p.vlines.push_back(30);
  p.y_min = 0;
  p.y_max = 1;
  p.width = 640;
  p.height = 360;
  write_line_plot(p, dir.file("gate.png"));
  const auto size = read_png_size(dir.file("gate.png"));
  EXPECT_EQ(size.width, 640);
  EXPECT_EQ(size.height, 360);
  EXPECT_GT(std::filesystem::file_size(dir.file("gate.png")), 1000u);
  // Only the final file is left behind.
  int files = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST(Plot, BarChartAndErrors) {
  test::TempDir dir;
  BarChart b{"Success by variant", "success (%)", {"none", "pathway1", "pathway2", "full"}, {5, 20, 12.5, 42.5}};
  b.y_max = 100;
  write_bar_chart(b, dir.file("bars.png"));
  const auto size = read_png_size(dir.file("bars.png"));
  EXPECT_EQ(size.width, 800);
  EXPECT_EQ(size.height, 500);
  EXPECT_THROW(write_bar_chart(BarChart{"x", "y", {"a"}, {}}, dir.file("bad.png")), Error);
  EXPECT_THROW(write_line_plot(LinePlot{}, dir.file("bad.png")), Error);
  {
    std::ofstream f(dir.file("not.png"));
    f << "definitely not a png file";
  }
  EXPECT_THROW(read_png_size(dir.file("not.png")), Error);
}

}  // namespace
}  // namespace mvam::eval
