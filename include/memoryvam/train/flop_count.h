#pragma once
// FLOPs of a piece of work, counted by libtorch's profiler (with_flops): it counts the multiply-adds of
// aten::mm / addmm / bmm / baddbmm / conv2d (and elementwise mul/add) from their input shapes, 2 FLOPs per
// multiply-add. Backward kernels are not all counted (convolution_backward is not), so training-step figures use
// the standard estimate step ≈ 3 × forward (backward ≈ 2 × forward).
#include <cstdint>
#include <functional>

namespace mvam::train {

/// FLOPs of the operators `fn` runs on this thread (forward work; run it under no_grad or not, as you like).
double count_flops(const std::function<void()>& fn);

}  // namespace mvam::train
