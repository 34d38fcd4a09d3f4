// MP4 writing: the file decodes with libavformat to the same number of frames, at the same size, close to the input.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "memoryvam/core/error.h"
#include "memoryvam/sim/video_writer.h"

#include "support/temp_dir.h"

namespace mvam::sim {
namespace {

namespace fs = std::filesystem;

using ScratchDir = mvam::test::TempDir;

// A smooth moving pattern (video codecs are lossy on noise, near-exact on smooth content).
Image moving_frame(int w, int h, int t) {
  Image im(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      im.at(x, y, 0) = static_cast<uint8_t>(128 + 100 * std::sin(0.1 * (x + 2 * t)));
      im.at(x, y, 1) = static_cast<uint8_t>(128 + 100 * std::cos(0.08 * (y - t)));
      im.at(x, y, 2) = static_cast<uint8_t>((x + y) * 255 / (w + h));
    }
  return im;
}

double mean_abs_diff(const Image& a, const Image& b) {
  double s = 0;
  for (size_t i = 0; i < a.pixels.size(); ++i) s += std::abs(int(a.pixels[i]) - int(b.pixels[i]));
  return s / static_cast<double>(a.pixels.size());
}

void write_and_check(const std::string& codec, const std::string& path, const std::string& decoder) {
  const int w = 64, h = 48, n = 25;
  std::vector<Image> frames;
  {
    VideoWriter v(path, w, h, {/*fps=*/10, codec});
    for (int t = 0; t < n; ++t) {
      frames.push_back(moving_frame(w, h, t));
      v.add_frame(frames.back());
    }
    EXPECT_FALSE(fs::exists(path));  // only the temporary exists before close()
    v.close();
    EXPECT_EQ(v.frames_written(), n);
    if (!codec.empty()) EXPECT_EQ(v.codec_name(), codec);
  }
  ASSERT_TRUE(fs::exists(path));
  const DecodedVideo d = read_video(path);
  EXPECT_EQ(d.frame_count, n);
  ASSERT_EQ(static_cast<int>(d.frames.size()), n);
  EXPECT_EQ(d.width, w);
  EXPECT_EQ(d.height, h);
  EXPECT_NEAR(d.fps, 10.0, 1e-6);
  EXPECT_EQ(d.codec, decoder);
  // Lossy, but each decoded frame is close to its own input and further from a different one.
  for (int t : {0, 12, 24}) {
    const double same = mean_abs_diff(d.frames[t], frames[t]);
    EXPECT_LT(same, 6.0) << "frame " << t;
  }
  EXPECT_GT(mean_abs_diff(d.frames[0], frames[24]), 3 * mean_abs_diff(d.frames[0], frames[0]) + 1.0);
}

TEST(VideoWriter, DefaultCodecMp4Decodes) {
  ScratchDir dir;
  const std::string codec = default_video_codec();
  std::printf("default encoder: %s\n", codec.c_str());
  ASSERT_TRUE(codec == "libx264" || codec == "mpeg4") << codec;
  write_and_check("", dir.file("default.mp4"), codec == "libx264" ? "h264" : "mpeg4");
}

TEST(VideoWriter, Mpeg4FallbackDecodes) {
  ScratchDir dir;
  write_and_check("mpeg4", dir.file("mpeg4.mp4"), "mpeg4");
}

TEST(VideoWriter, OddSizeAndErrors) {
  ScratchDir dir;
  // Odd frames are encoded at the next even size.
  {
    VideoWriter v(dir.file("odd.mp4"), 33, 17);
    for (int t = 0; t < 5; ++t) v.add_frame(moving_frame(33, 17, t));
    v.close();
  }
  const DecodedVideo d = read_video(dir.file("odd.mp4"), /*keep_frames=*/false);
  EXPECT_EQ(d.frame_count, 5);
  EXPECT_TRUE(d.frames.empty());
  EXPECT_EQ(d.width, 34);
  EXPECT_EQ(d.height, 18);
  // A writer destroyed without close() leaves nothing behind.
  { VideoWriter v(dir.file("dropped.mp4"), 16, 16); v.add_frame(moving_frame(16, 16, 0)); }
  EXPECT_FALSE(fs::exists(dir.file("dropped.mp4")));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
  // Wrong frame size, unknown codec, missing file.
  VideoWriter v(dir.file("x.mp4"), 16, 16);
  EXPECT_THROW(v.add_frame(moving_frame(8, 8, 0)), Error);
  EXPECT_THROW(VideoWriter(dir.file("y.mp4"), 16, 16, {10, "no_such_codec"}), Error);
  EXPECT_THROW(read_video(dir.file("absent.mp4")), Error);
}

}  // namespace
}  // namespace mvam::sim
