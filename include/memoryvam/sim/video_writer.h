#pragma once
// MP4 videos through FFmpeg's libraries (libavformat / libavcodec / libswscale): H.264 through libx264 when that
// encoder is present, MPEG-4 Part 2 otherwise. Frames go in as upright RGB; the file is written under a temporary
// name and renamed into place by close().
//
//   mvam::sim::VideoWriter video("episode.mp4", 128, 128, {.fps = 10});
//   for (...) video.add_frame(obs.agentview_rgb.data());
//   video.close();
//
// read_video() decodes a file back to RGB frames (tests and tools use it to check what was written).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "memoryvam/sim/image_io.h"

namespace mvam::sim {

struct VideoWriterOptions {
  int fps = 10;           ///< frame rate (the env's control rate by default)
  std::string codec;      ///< "" = libx264 if available, else mpeg4; or an encoder name ("libx264", "mpeg4")
  int quality = 20;       ///< libx264 CRF (lower = better); for mpeg4, the fixed quantiser is quality / 8 + 1
};

class VideoWriter {
 public:
  /// Opens the encoder for width x height RGB frames. Odd sizes are encoded at the next even size (yuv420p needs
  /// even dimensions). Throws mvam::Error when no encoder or output can be opened.
  VideoWriter(std::string path, int width, int height, VideoWriterOptions options = {});
  ~VideoWriter();  ///< without close(), discards the temporary file
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;

  /// Encodes one frame of width * height * 3 bytes, upright RGB.
  void add_frame(const uint8_t* rgb);
  /// Encodes an Image of the writer's size with 3 channels.
  void add_frame(const Image& image);
  /// Flushes the encoder, writes the trailer and renames the file into place.
  void close();

  int64_t frames_written() const { return frames_; }
  const std::string& codec_name() const { return codec_name_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_, temp_, codec_name_;
  int width_, height_;
  int64_t frames_ = 0;
  bool closed_ = false;
};

/// The encoder `VideoWriterOptions{}.codec = ""` would pick here: "libx264" or "mpeg4".
std::string default_video_codec();

struct DecodedVideo {
  int width = 0, height = 0;
  double fps = 0.0;
  std::string codec;          ///< decoder name, e.g. "h264"
  std::vector<Image> frames;  ///< RGB, upright; empty when decoded with keep_frames = false
  int64_t frame_count = 0;    ///< frames decoded
};

/// Decodes every frame of a video file. Throws mvam::Error naming the path when it cannot be opened or decoded.
DecodedVideo read_video(const std::string& path, bool keep_frames = true);

}  // namespace mvam::sim
