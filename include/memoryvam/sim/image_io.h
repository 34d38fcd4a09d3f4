#pragma once
// 8-bit images in memory, PNG files through libpng, and contact sheets (frames tiled on a grid) for episode
// previews.
//
//   mvam::sim::Image frame = mvam::sim::Image::from_rgb(obs.agentview_rgb.data(), obs.width, obs.height);
//   mvam::sim::write_png("frame.png", frame);
//   mvam::sim::Image sheet = mvam::sim::contact_sheet(frames, {.columns = 8});
#include <cstdint>
#include <string>
#include <vector>

namespace mvam::sim {

/// An 8-bit image, row-major, upright (row 0 is the top), channels interleaved: 1 = gray, 3 = RGB, 4 = RGBA.
struct Image {
  int width = 0, height = 0, channels = 3;
  std::vector<uint8_t> pixels;  ///< height * width * channels bytes

  Image() = default;
  /// A width x height image of `channels` channels, every byte set to `fill`.
  Image(int width, int height, int channels = 3, uint8_t fill = 0);
  /// Copies an upright RGB buffer of width * height * 3 bytes.
  static Image from_rgb(const uint8_t* rgb, int width, int height);

  uint8_t* row(int y) { return pixels.data() + static_cast<size_t>(y) * width * channels; }
  const uint8_t* row(int y) const { return pixels.data() + static_cast<size_t>(y) * width * channels; }
  uint8_t& at(int x, int y, int c) { return row(y)[x * channels + c]; }
  uint8_t at(int x, int y, int c) const { return row(y)[x * channels + c]; }
  bool empty() const { return width == 0 || height == 0; }
};

/// Writes `image` as an 8-bit PNG (gray, RGB or RGBA), through a temporary file renamed into place.
/// Throws mvam::Error naming the path on failure.
void write_png(const std::string& path, const Image& image);

/// Reads a PNG as 8-bit: palette images become RGB, 16-bit samples are reduced, gray+alpha becomes RGBA.
/// Throws mvam::Error naming the path for a missing, truncated or non-PNG file.
Image read_png(const std::string& path);

struct ContactSheetOptions {
  int columns = 8;          ///< tiles per row (fewer when there are fewer frames)
  int gap = 2;              ///< grid line width in pixels between and around tiles
  uint8_t grid_value = 40;  ///< grid colour (gray level)
};

/// Tiles `frames` (all of the same size and channel count) left to right, top to bottom, separated by grid lines.
/// The sheet is columns*(w+gap)+gap wide and rows*(h+gap)+gap tall; unused tiles stay grid-coloured.
Image contact_sheet(const std::vector<Image>& frames, const ContactSheetOptions& options = {});

/// Indices of `count` frames spread evenly over [0, total), always including the first and the last.
std::vector<int> evenly_spaced(int total, int count);

}  // namespace mvam::sim
