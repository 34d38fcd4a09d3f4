#include "memoryvam/eval/generated_stop_ratio.h"

#include <algorithm>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "memoryvam/core/progress.h"
#include "memoryvam/core/shape.h"

namespace mvam::eval {

StopClips stop_clips(const std::vector<HeldOutDemo>& demos, const backbone::VideoShape& shape,
                     const metrics::StopWindows& windows) {
  const int64_t r = shape.context_frames;
  StopClips clips;
  clips.after_frames = windows.post;
  std::vector<at::Tensor> before, after;
  int64_t skipped = 0;
  for (const auto& d : demos) {
    const int64_t t_star = d.completion_step;
    // t* may equal the demonstration's length (the last subgoal counted after its last step): no frame t* then.
    if (t_star < r || t_star >= d.length()) {
      ++skipped;
      continue;
    }
    const int64_t t0 = std::max(r - 1, t_star - windows.pre);
    before.push_back(d.latents.narrow(0, t0 - r + 1, r));
    after.push_back(d.latents.narrow(0, t_star - r + 1, r));
    clips.before_histories.push_back(d.embeddings.narrow(0, 0, t0 + 1).contiguous());
    clips.after_histories.push_back(d.embeddings.narrow(0, 0, t_star + 1).contiguous());
    clips.tasks.push_back(d.task);
    clips.instructions.push_back(d.instruction);
    clips.t_star.push_back(t_star);
    clips.before_frames.push_back(t_star - t0);
  }
  if (skipped > 0)
    spdlog::info("stop ratio: {} demo(s) without a completion step t* ≥ r = {} inside the recording were skipped",
                 skipped, r);
  if (before.empty()) return clips;
  clips.before_context = at::stack(before);
  clips.after_context = at::stack(after);
  return clips;
}

namespace {

// Decoded frames [n, 3, S, S] in [−1, 1] -> [n, S, S, 3] in [0, 255], the layout the stop ratio reads.
at::Tensor to_video_thwc(const at::Tensor& decoded) { return decoded.add(1.0).mul(127.5).permute({0, 2, 3, 1}); }

// For clips [s, s + B): the decoded last context frame followed by the first n_b generated frames of each clip.
std::vector<at::Tensor> generated_videos(train::Stage1ModelImpl& model, const at::Tensor& context,
                                         const std::vector<std::string>& instructions,
                                         const std::vector<at::Tensor>& histories, const std::vector<int64_t>& frames,
                                         const VideoPredictionOptions& sampling, uint64_t seed) {
  const int64_t H = model.backbone->video_shape().future_frames;
  const int64_t longest = *std::max_element(frames.begin(), frames.end());
  const int64_t chunks = (longest + H - 1) / H;
  const at::Tensor pred = predict_clips(model, context, instructions, histories, chunks, sampling.num_steps(), seed);
  const at::Tensor last = context.select(1, context.size(1) - 1);  // [B, C, h, w]
  std::vector<at::Tensor> out;
  for (size_t b = 0; b < frames.size(); ++b) {
    const auto i = static_cast<int64_t>(b);
    const at::Tensor z = at::cat({last.narrow(0, i, 1), pred[i].narrow(0, 0, frames[b])}, 0);  // [1 + n_b, C, h, w]
    out.push_back(to_video_thwc(decode_latents(model, z)));
  }
  return out;
}

}  // namespace

GeneratedStopResult generated_stop_ratios(train::Stage1ModelImpl& model, const StopClips& clips,
                                          const metrics::StopRatioOptions& stop,
                                          const VideoPredictionOptions& sampling) {
  sampling.validate();
  torch::NoGradGuard no_grad;
  model.eval();
  const backbone::VideoShape vs = model.backbone->video_shape();
  const int64_t N = clips.size();
  check_shape(clips.after_context, {N, vs.context_frames, vs.channels, vs.height, vs.width},
              "clips.after_context [N, r, C, h, w]");
  GeneratedStopResult result;
  result.memory = model.memory_config.in_backbone();
  result.tasks = clips.tasks;
  core::Progress bar("generated stop ratio", N, "clip");
  for (int64_t s = 0; s < N; s += sampling.batch_size()) {
    const int64_t B = std::min(sampling.batch_size(), N - s);
    auto slice = [&](const auto& v) { return std::vector(v.begin() + s, v.begin() + s + B); };
    const auto instructions = slice(clips.instructions);
    // Both rollouts of a batch draw the same noise (seed + batch offset): the two videos differ by their context
    // and memory only.
    const uint64_t seed = sampling.seed() + static_cast<uint64_t>(s);
    const auto before = generated_videos(model, clips.before_context.narrow(0, s, B), instructions,
                                         slice(clips.before_histories), slice(clips.before_frames), sampling, seed);
    const auto after = generated_videos(model, clips.after_context.narrow(0, s, B), instructions,
                                        slice(clips.after_histories), std::vector<int64_t>(B, clips.after_frames),
                                        sampling, seed);
    for (int64_t b = 0; b < B; ++b) result.ratios.push_back(metrics::stop_ratio_split(before[b], after[b], stop));
    bar.update(B);
  }
  bar.finish();
  return result;
}

}  // namespace mvam::eval
