#pragma once
// FLOPs of a piece of work, counted by libtorch's profiler (with_flops): the multiply-adds of aten::mm / addmm /
// bmm / baddbmm (and elementwise mul/add) from their input shapes, 2 FLOPs per multiply-add (tested by hand).
// LIMITATION: with libtorch 1.13's legacy profiler aten::conv2d reports 0 FLOPs (measured), so for models with
// convolutions (the UNet, the autoencoder) the count is a LOWER BOUND covering attention and linear layers only.
// Backward kernels are not all counted either, so training-step figures use step ≈ 3 × forward.
#include <cstdint>
#include <functional>

namespace mvam::train {

/// FLOPs of the operators `fn` runs on this thread (forward work; run it under no_grad or not, as you like).
double count_flops(const std::function<void()>& fn);

}  // namespace mvam::train
