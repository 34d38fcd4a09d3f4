#include "memoryvam/sim/image_io.h"

#include <png.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <string>

#include "memoryvam/core/atomic_file.h"
#include "memoryvam/core/error.h"

namespace mvam::sim {

namespace {

// libpng's simplified API describes 8-bit layouts by format flags.
png_uint_32 png_format_for(int channels, const std::string& path) {
  switch (channels) {
    case 1: return PNG_FORMAT_GRAY;
    case 3: return PNG_FORMAT_RGB;
    case 4: return PNG_FORMAT_RGBA;
    default: throw Error(path + ": cannot write a PNG with " + std::to_string(channels) + " channels (1, 3 or 4)");
  }
}

}  // namespace

Image::Image(int w, int h, int c, uint8_t fill) : width(w), height(h), channels(c) {
  if (w < 0 || h < 0 || (c != 1 && c != 3 && c != 4))
    throw Error("Image: bad size " + std::to_string(w) + "x" + std::to_string(h) + "x" + std::to_string(c));
  pixels.assign(static_cast<size_t>(w) * h * c, fill);
}

Image Image::from_rgb(const uint8_t* rgb, int w, int h) {
  Image im(w, h, 3);
  if (!rgb) throw Error("Image::from_rgb: null pixel pointer");
  std::memcpy(im.pixels.data(), rgb, im.pixels.size());
  return im;
}

void write_png(const std::string& path, const Image& image) {
  if (image.empty()) throw Error(path + ": cannot write an empty image");
  if (image.pixels.size() != static_cast<size_t>(image.width) * image.height * image.channels)
    throw Error(path + ": image buffer size does not match its width, height and channels");
  // Encode into memory (libpng's simplified API reports errors instead of longjmp-ing), then write atomically.
  png_image png;
  std::memset(&png, 0, sizeof png);
  png.version = PNG_IMAGE_VERSION;
  png.width = static_cast<png_uint_32>(image.width);
  png.height = static_cast<png_uint_32>(image.height);
  png.format = png_format_for(image.channels, path);
  png_alloc_size_t size = 0;
  const png_int_32 stride = image.width * image.channels;
  if (!png_image_write_to_memory(&png, nullptr, &size, 0, image.pixels.data(), stride, nullptr))
    throw Error(path + ": PNG encoding failed: " + png.message);
  std::string bytes(size, '\0');
  if (!png_image_write_to_memory(&png, bytes.data(), &size, 0, image.pixels.data(), stride, nullptr))
    throw Error(path + ": PNG encoding failed: " + png.message);
  bytes.resize(size);
  core::write_file_atomic(path, bytes);
}

Image read_png(const std::string& path) {
  if (!std::filesystem::exists(path)) throw Error(path + ": PNG file does not exist");
  png_image png;
  std::memset(&png, 0, sizeof png);
  png.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&png, path.c_str()))
    throw Error(path + ": not a readable PNG: " + png.message);
  // Keep gray as gray; anything with colour becomes RGB; any alpha becomes RGBA.
  const bool alpha = (png.format & PNG_FORMAT_FLAG_ALPHA) != 0;
  const bool color = (png.format & PNG_FORMAT_FLAG_COLOR) != 0;
  int channels = 3;
  if (alpha) {
    png.format = PNG_FORMAT_RGBA;
    channels = 4;
  } else if (color) {
    png.format = PNG_FORMAT_RGB;
  } else {
    png.format = PNG_FORMAT_GRAY;
    channels = 1;
  }
  Image im(static_cast<int>(png.width), static_cast<int>(png.height), channels);
  if (!png_image_finish_read(&png, nullptr, im.pixels.data(), static_cast<png_int_32>(png.width) * channels,
                             nullptr)) {
    const std::string msg = png.message;
    png_image_free(&png);
    throw Error(path + ": PNG decoding failed (truncated or corrupt?): " + msg);
  }
  return im;
}

Image contact_sheet(const std::vector<Image>& frames, const ContactSheetOptions& o) {
  if (frames.empty()) throw Error("contact_sheet: no frames");
  if (o.columns < 1 || o.gap < 0) throw Error("contact_sheet: columns must be >= 1 and gap >= 0");
  const int w = frames[0].width, h = frames[0].height, c = frames[0].channels;
  for (size_t i = 0; i < frames.size(); ++i)
    if (frames[i].width != w || frames[i].height != h || frames[i].channels != c)
      throw Error("contact_sheet: frame " + std::to_string(i) + " differs in size from frame 0");
  // Grid geometry: a gap-wide line around every tile.
  const int n = static_cast<int>(frames.size());
  const int cols = std::min(o.columns, n);
  const int rows = (n + cols - 1) / cols;
  Image sheet(cols * (w + o.gap) + o.gap, rows * (h + o.gap) + o.gap, c, o.grid_value);
  // Copy each frame row by row into its tile.
  for (int i = 0; i < n; ++i) {
    const int x0 = o.gap + (i % cols) * (w + o.gap);
    const int y0 = o.gap + (i / cols) * (h + o.gap);
    for (int y = 0; y < h; ++y)
      std::memcpy(sheet.row(y0 + y) + static_cast<size_t>(x0) * c, frames[i].row(y), static_cast<size_t>(w) * c);
  }
  return sheet;
}

std::vector<int> evenly_spaced(int total, int count) {
  std::vector<int> out;
  if (total <= 0 || count <= 0) return out;
  if (count >= total) {
    for (int i = 0; i < total; ++i) out.push_back(i);
    return out;
  }
  if (count == 1) return {0};
  for (int k = 0; k < count; ++k)
    out.push_back(static_cast<int>((static_cast<int64_t>(k) * (total - 1) + (count - 1) / 2) / (count - 1)));
  return out;
}

}  // namespace mvam::sim
