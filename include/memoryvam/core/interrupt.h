#pragma once
// SIGINT / SIGTERM stop long commands cleanly. main() installs the handlers; the first signal only sets a flag
// (and restores the default action, so a second one kills at once, unless a supervisor defers it: DeferSecondStop);
// long loops call check_stop() between units of work — core::Progress::update() does, so every loop that shows
// progress stops within one unit. check_stop() throws Interrupted: RAII temporaries (AtomicFile, DatasetWriter)
// delete themselves while it unwinds, the trainer writes a checkpoint of the finished step first, and main exits
// with 128 + the signal (130 SIGINT, 143 SIGTERM).
#include <exception>
#include <string>

namespace mvam::core {

/// Thrown by check_stop(). Deliberately not an mvam::Error, so code that handles bad input never swallows it.
class Interrupted : public std::exception {
 public:
  explicit Interrupted(int signal);
  const char* what() const noexcept override { return message_.c_str(); }
  int signal() const { return signal_; }
  /// The process exit code for this signal: 128 + signal.
  int exit_code() const { return 128 + signal_; }

 private:
  int signal_;
  std::string message_;
};

/// Routes SIGINT and SIGTERM to the stop flag (idempotent).
void install_stop_handlers();
/// The signal that asked to stop, or 0.
int stop_signal();
/// How many stop signals came (a supervisor acts on the second: DeferSecondStop).
int stop_count();
/// Throws Interrupted when a stop was asked for.
void check_stop();
/// While one exists, a second stop signal does not end this process at once: it is counted, so a supervisor of child
/// processes (child_processes.h) can kill them before it exits instead of leaving them to run on unsupervised; a
/// third one ends the process at once.
class DeferSecondStop {
 public:
  DeferSecondStop();
  ~DeferSecondStop();
  DeferSecondStop(const DeferSecondStop&) = delete;
  DeferSecondStop& operator=(const DeferSecondStop&) = delete;
};

/// Sets the flag and counts one signal as a signal would; 0 clears both (tests).
void request_stop_for_test(int signal);

}  // namespace mvam::core
