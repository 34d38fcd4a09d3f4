#include "memoryvam/train/flop_count.h"

#include <torch/csrc/autograd/profiler_legacy.h>

namespace mvam::train {

double count_flops(const std::function<void()>& fn) {
  namespace prof = torch::autograd::profiler;
  prof::ProfilerConfig config(prof::ProfilerState::CPU, /*report_input_shapes=*/true, /*profile_memory=*/false,
                              /*with_stack=*/false, /*with_flops=*/true);
  prof::enableProfilerLegacy(config);
  try {
    fn();
  } catch (...) {
    prof::disableProfilerLegacy();
    throw;
  }
  prof::thread_event_lists events = prof::disableProfilerLegacy();
  double flops = 0.0;
  for (auto& list : events)
    for (auto& e : list) flops += static_cast<double>(e.flops());
  return flops;
}

}  // namespace mvam::train
