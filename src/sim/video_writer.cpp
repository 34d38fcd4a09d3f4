#include "memoryvam/sim/video_writer.h"

#include <unistd.h>

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

#include <cstdio>
#include <filesystem>
#include <mutex>

#include "memoryvam/core/error.h"

namespace mvam::sim {

namespace {

// FFmpeg logs encoder banners and statistics at info level; only real errors should reach the terminal.
void quiet_ffmpeg() {
  static std::once_flag once;
  std::call_once(once, [] { av_log_set_level(AV_LOG_ERROR); });
}

std::string av_error(int code) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {0};
  av_strerror(code, buf, sizeof buf);
  return buf;
}

void check_av(int rc, const std::string& what) {
  if (rc < 0) throw Error(what + ": " + av_error(rc));
}

const AVCodec* find_encoder(const std::string& name) {
  if (name.empty()) {
    if (const AVCodec* c = avcodec_find_encoder_by_name("libx264")) return c;
    return avcodec_find_encoder(AV_CODEC_ID_MPEG4);
  }
  return avcodec_find_encoder_by_name(name.c_str());
}

}  // namespace

std::string default_video_codec() {
  quiet_ffmpeg();
  const AVCodec* c = find_encoder("");
  return c ? c->name : "";
}

// Everything FFmpeg allocates for one output file, freed in reverse order.
struct VideoWriter::Impl {
  AVFormatContext* fmt = nullptr;
  AVCodecContext* enc = nullptr;
  AVStream* stream = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  SwsContext* sws = nullptr;
  bool header_written = false;

  ~Impl() {
    if (sws) sws_freeContext(sws);
    av_packet_free(&packet);
    av_frame_free(&frame);
    avcodec_free_context(&enc);
    if (fmt) {
      if (fmt->pb) avio_closep(&fmt->pb);
      avformat_free_context(fmt);
    }
  }

  // Sends one frame (nullptr = flush) and writes every packet the encoder hands back.
  void encode(const AVFrame* f, const std::string& path) {
    check_av(avcodec_send_frame(enc, f), path + ": encoding a frame failed");
    for (;;) {
      const int rc = avcodec_receive_packet(enc, packet);
      if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF) return;
      check_av(rc, path + ": encoding a frame failed");
      // Every frame lasts one tick; without a duration the MP4 edit list drops the last frame.
      if (packet->duration <= 0) packet->duration = 1;
      av_packet_rescale_ts(packet, enc->time_base, stream->time_base);
      packet->stream_index = stream->index;
      check_av(av_interleaved_write_frame(fmt, packet), path + ": writing a packet failed (disk full?)");
    }
  }
};

VideoWriter::VideoWriter(std::string path, int width, int height, VideoWriterOptions options)
    : impl_(std::make_unique<Impl>()), path_(std::move(path)), width_(width), height_(height) {
  quiet_ffmpeg();
  if (width <= 0 || height <= 0)
    throw Error(path_ + ": video size " + std::to_string(width) + "x" + std::to_string(height) + " must be positive");
  if (options.fps <= 0) throw Error(path_ + ": fps must be positive");
  const std::filesystem::path p(path_);
  if (p.has_parent_path() && !std::filesystem::exists(p.parent_path()))
    throw Error(path_ + ": folder " + p.parent_path().string() + " does not exist; create it first");
  temp_ = path_ + ".tmp." + std::to_string(::getpid());
  Impl& m = *impl_;

  // Container: MP4 named explicitly, because the temporary name's extension is not .mp4.
  check_av(avformat_alloc_output_context2(&m.fmt, nullptr, "mp4", temp_.c_str()), path_ + ": cannot set up MP4 output");
  const AVCodec* codec = find_encoder(options.codec);
  if (!codec)
    throw Error(path_ + ": video encoder '" + (options.codec.empty() ? "libx264/mpeg4" : options.codec) +
                "' not available in this libavcodec");
  codec_name_ = codec->name;
  m.stream = avformat_new_stream(m.fmt, nullptr);
  m.enc = avcodec_alloc_context3(codec);
  if (!m.stream || !m.enc) throw Error(path_ + ": out of memory setting up the encoder");

  // Encoder: yuv420p at even dimensions, one thread (the CPU is shared with training), constant quality.
  m.enc->width = (width + 1) & ~1;
  m.enc->height = (height + 1) & ~1;
  m.enc->pix_fmt = AV_PIX_FMT_YUV420P;
  m.enc->time_base = AVRational{1, options.fps};
  m.enc->framerate = AVRational{options.fps, 1};
  m.enc->gop_size = 2 * options.fps;
  m.enc->thread_count = 1;
  if (codec_name_ == "libx264") {
    av_opt_set(m.enc->priv_data, "crf", std::to_string(options.quality).c_str(), 0);
    av_opt_set(m.enc->priv_data, "preset", "veryfast", 0);
  } else {
    m.enc->flags |= AV_CODEC_FLAG_QSCALE;
    m.enc->global_quality = FF_QP2LAMBDA * (options.quality / 8 + 1);
  }
  if (m.fmt->oformat->flags & AVFMT_GLOBALHEADER) m.enc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  check_av(avcodec_open2(m.enc, codec, nullptr), path_ + ": cannot open encoder " + codec_name_);
  check_av(avcodec_parameters_from_context(m.stream->codecpar, m.enc), path_ + ": cannot copy encoder parameters");
  m.stream->time_base = m.enc->time_base;

  // Output file and header.
  check_av(avio_open(&m.fmt->pb, temp_.c_str(), AVIO_FLAG_WRITE), path_ + ": cannot open " + temp_ + " for writing");
  check_av(avformat_write_header(m.fmt, nullptr), path_ + ": cannot write the MP4 header");
  m.header_written = true;

  // Reusable frame, packet and RGB -> YUV converter.
  m.frame = av_frame_alloc();
  m.packet = av_packet_alloc();
  if (!m.frame || !m.packet) throw Error(path_ + ": out of memory allocating frames");
  m.frame->format = m.enc->pix_fmt;
  m.frame->width = m.enc->width;
  m.frame->height = m.enc->height;
  check_av(av_frame_get_buffer(m.frame, 0), path_ + ": cannot allocate a frame");
  m.sws = sws_getContext(width, height, AV_PIX_FMT_RGB24, m.enc->width, m.enc->height, AV_PIX_FMT_YUV420P,
                         SWS_BICUBIC, nullptr, nullptr, nullptr);
  if (!m.sws) throw Error(path_ + ": cannot set up the RGB to YUV converter");
}

VideoWriter::~VideoWriter() {
  impl_.reset();
  if (!closed_) std::remove(temp_.c_str());
}

void VideoWriter::add_frame(const uint8_t* rgb) {
  if (closed_) throw Error(path_ + ": add_frame() after close()");
  if (!rgb) throw Error(path_ + ": add_frame() got a null pixel pointer");
  Impl& m = *impl_;
  check_av(av_frame_make_writable(m.frame), path_ + ": frame buffer not writable");
  const uint8_t* src[1] = {rgb};
  const int src_stride[1] = {3 * width_};
  sws_scale(m.sws, src, src_stride, 0, height_, m.frame->data, m.frame->linesize);
  m.frame->pts = frames_;
  m.encode(m.frame, path_);
  ++frames_;
}

void VideoWriter::add_frame(const Image& image) {
  if (image.width != width_ || image.height != height_ || image.channels != 3)
    throw Error(path_ + ": frame is " + std::to_string(image.width) + "x" + std::to_string(image.height) + "x" +
                std::to_string(image.channels) + ", the video is " + std::to_string(width_) + "x" +
                std::to_string(height_) + "x3");
  add_frame(image.pixels.data());
}

void VideoWriter::close() {
  if (closed_) return;
  Impl& m = *impl_;
  // Drain the encoder's delayed frames, finish the container, then move the file into place.
  m.encode(nullptr, path_);
  check_av(av_write_trailer(m.fmt), path_ + ": cannot write the MP4 trailer");
  check_av(avio_closep(&m.fmt->pb), path_ + ": closing " + temp_ + " failed (disk full?)");
  std::error_code ec;
  std::filesystem::rename(temp_, path_, ec);
  if (ec) throw Error(path_ + ": cannot rename " + temp_ + " into place: " + ec.message());
  closed_ = true;
}

DecodedVideo read_video(const std::string& path, bool keep_frames) {
  quiet_ffmpeg();
  if (!std::filesystem::exists(path)) throw Error(path + ": video file does not exist");
  // Owned FFmpeg state, released on every exit path.
  struct State {
    AVFormatContext* fmt = nullptr;
    AVCodecContext* dec = nullptr;
    AVFrame* frame = nullptr;
    AVPacket* packet = nullptr;
    SwsContext* sws = nullptr;
    ~State() {
      if (sws) sws_freeContext(sws);
      av_packet_free(&packet);
      av_frame_free(&frame);
      avcodec_free_context(&dec);
      if (fmt) avformat_close_input(&fmt);
    }
  } s;
  check_av(avformat_open_input(&s.fmt, path.c_str(), nullptr, nullptr), path + ": cannot open video");
  check_av(avformat_find_stream_info(s.fmt, nullptr), path + ": cannot read stream info");
  const AVCodec* codec = nullptr;
  const int index = av_find_best_stream(s.fmt, AVMEDIA_TYPE_VIDEO, -1, -1, &codec, 0);
  check_av(index, path + ": no decodable video stream");
  AVStream* stream = s.fmt->streams[index];
  s.dec = avcodec_alloc_context3(codec);
  check_av(avcodec_parameters_to_context(s.dec, stream->codecpar), path + ": bad codec parameters");
  s.dec->thread_count = 1;
  check_av(avcodec_open2(s.dec, codec, nullptr), path + ": cannot open decoder");
  s.frame = av_frame_alloc();
  s.packet = av_packet_alloc();

  DecodedVideo out;
  out.width = s.dec->width;
  out.height = s.dec->height;
  out.codec = codec->name;
  const AVRational rate = stream->avg_frame_rate.num ? stream->avg_frame_rate : stream->r_frame_rate;
  out.fps = rate.den ? av_q2d(rate) : 0.0;

  // Convert one decoded frame to RGB and keep it.
  auto take = [&] {
    ++out.frame_count;
    if (!keep_frames) return;
    s.sws = sws_getCachedContext(s.sws, s.frame->width, s.frame->height, static_cast<AVPixelFormat>(s.frame->format),
                                 s.frame->width, s.frame->height, AV_PIX_FMT_RGB24, SWS_BICUBIC, nullptr, nullptr,
                                 nullptr);
    if (!s.sws) throw Error(path + ": cannot convert decoded frames to RGB");
    Image im(s.frame->width, s.frame->height, 3);
    uint8_t* dst[1] = {im.pixels.data()};
    const int dst_stride[1] = {3 * im.width};
    sws_scale(s.sws, s.frame->data, s.frame->linesize, 0, s.frame->height, dst, dst_stride);
    out.frames.push_back(std::move(im));
  };
  auto drain = [&] {
    for (;;) {
      const int rc = avcodec_receive_frame(s.dec, s.frame);
      if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF) return;
      check_av(rc, path + ": decoding failed");
      take();
    }
  };
  // Read packets of the video stream, then flush the decoder.
  for (;;) {
    const int rc = av_read_frame(s.fmt, s.packet);
    if (rc == AVERROR_EOF) break;
    check_av(rc, path + ": reading a packet failed (truncated file?)");
    if (s.packet->stream_index == index) {
      const int sent = avcodec_send_packet(s.dec, s.packet);
      av_packet_unref(s.packet);
      check_av(sent, path + ": decoding failed");
      drain();
    } else {
      av_packet_unref(s.packet);
    }
  }
  check_av(avcodec_send_packet(s.dec, nullptr), path + ": flushing the decoder failed");
  drain();
  return out;
}

}  // namespace mvam::sim
