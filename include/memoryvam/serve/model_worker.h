#pragma once
// The policy server's model thread: every model call of every connection runs here, one at a time, in arrival
// order. Connections therefore never race on the shared weights or on libtorch's thread pool, and the network
// threads stay free to answer /healthz, handshakes and other frames while a plan is computed.
//
//   ModelWorker worker;                      // starts the thread
//   worker.submit([&] { episode.handle(m); });
//   worker.stop();                           // finishes the queued jobs, joins
//
// Batching across connections (one infer_batch per wait window) would replace the FIFO here; today each job is
// one connection's call (Policy keeps one batch-wide episode state, so rows of different episodes cannot share a
// call yet).
#include <condition_variable>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>

namespace mvam::serve {

class ModelWorker {
 public:
  ModelWorker();
  ~ModelWorker();
  ModelWorker(const ModelWorker&) = delete;
  ModelWorker& operator=(const ModelWorker&) = delete;

  /// Queues a job. Jobs must not throw (the server wraps each one); after stop() a job is dropped.
  void submit(std::function<void()> job);
  /// Runs the queued jobs, then joins the thread. Idempotent.
  void stop();
  /// Jobs waiting (not counting the running one).
  size_t queued() const;

 private:
  void loop();

  mutable std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> jobs_;
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace mvam::serve
