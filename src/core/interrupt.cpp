#include "memoryvam/core/interrupt.h"

#include <csignal>

namespace mvam::core {
namespace {

volatile std::sig_atomic_t g_stop_signal = 0;

extern "C" void on_stop_signal(int sig) {
  g_stop_signal = sig;
  std::signal(sig, SIG_DFL);  // a second Ctrl-C ends the process at once
}

}  // namespace

Interrupted::Interrupted(int signal)
    : signal_(signal),
      message_(std::string("interrupted by ") + (signal == SIGINT ? "SIGINT" : signal == SIGTERM ? "SIGTERM" : "a signal")) {}

void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = 0;  // no SA_RESTART: a blocking read returns, and the loop notices the flag sooner
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

int stop_signal() { return g_stop_signal; }

void check_stop() {
  if (const int sig = g_stop_signal) throw Interrupted(sig);
}

void request_stop_for_test(int signal) { g_stop_signal = signal; }

}  // namespace mvam::core
