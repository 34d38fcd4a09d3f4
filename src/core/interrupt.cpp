#include "memoryvam/core/interrupt.h"

#include <csignal>

namespace mvam::core {
namespace {

volatile std::sig_atomic_t g_stop_signal = 0;
volatile std::sig_atomic_t g_stop_count = 0;
volatile std::sig_atomic_t g_deferring = 0;

extern "C" void on_stop_signal(int sig) {
  g_stop_signal = sig;
  g_stop_count = g_stop_count + 1;
  // A second Ctrl-C ends the process at once; a supervisor takes the second itself (DeferSecondStop), a third ends it.
  if (g_deferring == 0 || g_stop_count >= 2) std::signal(sig, SIG_DFL);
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

int stop_count() { return g_stop_count; }

DeferSecondStop::DeferSecondStop() { g_deferring = 1; }

DeferSecondStop::~DeferSecondStop() {
  g_deferring = 0;
  // One signal came while deferring: the handler is still installed, so restore "the next one kills at once".
  if (g_stop_count == 1) std::signal(g_stop_signal, SIG_DFL);
}

void check_stop() {
  if (const int sig = g_stop_signal) throw Interrupted(sig);
}

void request_stop_for_test(int signal) {
  g_stop_signal = signal;
  g_stop_count = signal == 0 ? 0 : g_stop_count + 1;
}

}  // namespace mvam::core
