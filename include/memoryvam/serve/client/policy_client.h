#pragma once
// A blocking client for `memoryvam serve`, free of libtorch: a robot process links only this library
// (mvam_serve_client: Boost.Beast, msgpack-cxx and the wire codec).
//
//   mvam::serve::PolicyClientOptions opts;          // host 127.0.0.1, port 8000
//   opts.api_key = key;
//   mvam::serve::PolicyClient client(opts);
//   const auto& meta = client.metadata();             // image size, state size, action horizon, replan_every
//   client.reset();                                    // new episode on this connection
//   for (int64_t t = 0; !done; ++t) {
//     wire::ObservationMessage obs = ...;              // image [H, W, 3] uint8, state [D], prompt
//     if (t % meta.replan_every == 0) chunk = client.infer(obs);   // chunk.actions [H_a, 7]
//     else client.observe(obs);                                      // the memory still sees the frame
//   }
//
// A server error (text frame, then close 1011) and a refused handshake (401) throw mvam::Error with the server's
// message; the connection is unusable afterwards.
#include <cstdint>
#include <memory>
#include <string>

#include "memoryvam/serve/wire/observation_message.h"
#include "memoryvam/serve/wire/reply_message.h"

namespace mvam::serve {

/// Plain fields, not TORCH_ARG: this header must compile without libtorch.
struct PolicyClientOptions {
  std::string host = "127.0.0.1";
  uint16_t port = 8000;
  /// Sent as `Authorization: Api-Key <key>` when not empty.
  std::string api_key;
  /// Seconds to wait for the connection, the handshake and each reply.
  double timeout_s = 60.0;
};

class PolicyClient {
 public:
  /// Connects, performs the WebSocket handshake and reads the metadata frame.
  explicit PolicyClient(const PolicyClientOptions& options);
  ~PolicyClient();
  PolicyClient(const PolicyClient&) = delete;
  PolicyClient& operator=(const PolicyClient&) = delete;

  const wire::ServerMetadata& metadata() const { return metadata_; }
  /// Sends the observation with "infer": true and returns the chunk (reply.actions [H_a, action_dim]).
  wire::PolicyReply infer(wire::ObservationMessage observation);
  /// Sends the observation with "infer": false: the frame (and any history) reaches the memory, no plan.
  wire::PolicyReply observe(wire::ObservationMessage observation);
  /// Starts a new episode on this connection ({"reset": true}).
  wire::PolicyReply reset();
  /// Sends raw bytes as one binary frame and decodes the reply (tests, fault injection).
  wire::PolicyReply send_raw(const std::string& frame);
  /// Closes the connection normally (also done by the destructor).
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  wire::ServerMetadata metadata_;
};

}  // namespace mvam::serve
