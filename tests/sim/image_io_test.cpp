// PNG round trips are exact; contact sheets put each frame in its tile with grid lines between.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"
#include "memoryvam/sim/image_io.h"

#include "support/temp_dir.h"

namespace mvam::sim {
namespace {

namespace fs = std::filesystem;

using ScratchDir = mvam::test::TempDir;

Image noise_image(int w, int h, int c, unsigned seed) {
  std::mt19937 rng(seed);
  Image im(w, h, c);
  for (auto& p : im.pixels) p = static_cast<uint8_t>(rng() & 0xFF);
  return im;
}

TEST(ImageIo, PngRoundTripIsExact) {
  ScratchDir dir;
  for (int c : {1, 3, 4}) {
    const Image im = noise_image(37, 21, c, 100 + c);
    const std::string path = dir.file("im" + std::to_string(c) + ".png");
    write_png(path, im);
    const Image back = read_png(path);
    EXPECT_EQ(back.width, 37);
    EXPECT_EQ(back.height, 21);
    EXPECT_EQ(back.channels, c);
    EXPECT_EQ(back.pixels, im.pixels) << "channels " << c;
  }
  // Upright: row 0 of the buffer is row 0 of the file.
  Image marker(4, 3, 3, 0);
  marker.at(0, 0, 0) = 255;
  write_png(dir.file("m.png"), marker);
  EXPECT_EQ(read_png(dir.file("m.png")).at(0, 0, 0), 255);
  EXPECT_EQ(read_png(dir.file("m.png")).at(0, 2, 0), 0);
}

TEST(ImageIo, BadPngIsAClearError) {
  ScratchDir dir;
  write_png(dir.file("ok.png"), noise_image(64, 64, 3, 1));
  const std::string bytes = core::read_file(dir.file("ok.png"));
  std::ofstream(dir.file("cut.png"), std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  std::ofstream(dir.file("junk.png")) << "not a png";
  for (const char* name : {"cut.png", "junk.png", "absent.png"}) {
    try {
      read_png(dir.file(name));
      FAIL() << name << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(write_png(dir.file("no_such_dir/x.png"), noise_image(2, 2, 3, 1)), Error);
}

TEST(ImageIo, ContactSheetTilesFramesOnAGrid) {
  // Five 3x2 frames, each filled with its index * 10 + 1, in 3 columns with a 1-pixel grid of value 200.
  std::vector<Image> frames;
  for (int i = 0; i < 5; ++i) frames.emplace_back(3, 2, 3, static_cast<uint8_t>(i * 10 + 1));
  const Image sheet = contact_sheet(frames, {/*columns=*/3, /*gap=*/1, /*grid_value=*/200});
  ASSERT_EQ(sheet.width, 3 * (3 + 1) + 1);   // 13
  ASSERT_EQ(sheet.height, 2 * (2 + 1) + 1);  // 7
  // Tile (col 1, row 1) holds frame 4 at x 5..7, y 4..5.
  EXPECT_EQ(sheet.at(5, 4, 0), 41);
  EXPECT_EQ(sheet.at(7, 5, 2), 41);
  // Frame 0 at the top left, grid lines around it, the unused sixth tile grid-coloured.
  EXPECT_EQ(sheet.at(1, 1, 0), 1);
  EXPECT_EQ(sheet.at(0, 0, 0), 200);
  EXPECT_EQ(sheet.at(4, 1, 0), 200);
  EXPECT_EQ(sheet.at(1, 3, 0), 200);
  EXPECT_EQ(sheet.at(10, 5, 1), 200);
  // Frames of different sizes are rejected.
  frames.emplace_back(4, 2, 3);
  EXPECT_THROW(contact_sheet(frames), Error);
}

TEST(ImageIo, EvenlySpacedIncludesEnds) {
  EXPECT_EQ(evenly_spaced(10, 4), (std::vector<int>{0, 3, 6, 9}));
  EXPECT_EQ(evenly_spaced(3, 8), (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(evenly_spaced(100, 2), (std::vector<int>{0, 99}));
  EXPECT_EQ(evenly_spaced(5, 1), (std::vector<int>{0}));
  EXPECT_TRUE(evenly_spaced(0, 3).empty());
}

}  // namespace
}  // namespace mvam::sim
