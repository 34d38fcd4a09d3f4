// The server in-process, driven by the C++ client library: metadata, episodes per connection (concurrent clients,
// batched into shared model calls, each get what a one-at-a-time run gives), errors that close only their own connection, 401 before any model work,
// /healthz, and a drain that closes idle connections with 1001.
#include <gtest/gtest.h>

#include <thread>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <torch/torch.h>

#include "memoryvam/core/config.h"
#include "memoryvam/core/error.h"
#include "memoryvam/serve/client/policy_client.h"
#include "memoryvam/serve/policy_server.h"
#include "serve/tiny_policy.h"
#include "support/error_of.h"
#include "support/fixture.h"

using mvam::test::error_of;

using namespace mvam;
using namespace mvam::serve;

namespace {

using mvam::test::kBowl;
const std::string kKey = "test-key";

wire::ObservationMessage message(int64_t step, int64_t env = 0) {
  wire::ObservationMessage m;
  m.has_observation = true;
  m.image_height = m.image_width = 64;
  m.image.assign(64 * 64 * 3, static_cast<uint8_t>(40 + 20 * env));
  const int64_t x = (4 * step + 9 * env) % 48;
  for (int64_t h = 20; h < 36; ++h)
    for (int64_t w = x; w < x + 16; ++w)
      for (int64_t c = 0; c < 3; ++c) m.image[(h * 64 + w) * 3 + c] = 220;
  for (int i = 0; i < 8; ++i) m.state.push_back(-0.5f + i / 7.0f + 0.01f * step);
  m.prompt = kBowl;
  return m;
}

// Server on a free port in a thread; stopped and joined by the destructor.
struct RunningServer {
  explicit RunningServer(policy::Policy& p, PolicyServerOptions o = PolicyServerOptions().api_key(kKey))
      : server(p, o.port(0).handle_signals(false)), thread([this] { server.run(); }) {}
  ~RunningServer() { stop(); }
  void stop() {
    server.stop();
    if (thread.joinable()) thread.join();
  }
  PolicyClientOptions client(const std::string& key = kKey) const {
    PolicyClientOptions o;
    o.port = server.port();
    o.api_key = key;
    o.timeout_s = 120;
    return o;
  }
  PolicyServer server;
  std::thread thread;
};

// Chunks of one episode run over a client: infer every 4th frame, observe the rest.
std::vector<std::vector<float>> client_episode(PolicyClient& c, int64_t steps, int64_t env) {
  std::vector<std::vector<float>> chunks;
  for (int64_t t = 0; t < steps; ++t) {
    if (t % 4 == 0) chunks.push_back(c.infer(message(t, env)).actions);
    else c.observe(message(t, env));
  }
  return chunks;
}

std::pair<int, std::string> http_get(uint16_t port, const std::string& target) {
  namespace beast = boost::beast;
  namespace http = beast::http;
  boost::asio::io_context ioc;
  boost::asio::ip::tcp::resolver resolver(ioc);
  beast::tcp_stream stream(ioc);
  stream.connect(resolver.resolve("127.0.0.1", std::to_string(port)));
  http::request<http::empty_body> req{http::verb::get, target, 11};
  req.set(http::field::host, "127.0.0.1");
  http::write(stream, req);
  beast::flat_buffer buf;
  http::response<http::string_body> res;
  http::read(stream, buf, res);
  return {res.result_int(), res.body()};
}

}  // namespace

TEST(ServeServer, ConcurrentClientsEachGetTheirOwnEpisode) {
  policy::Policy proto = test::serve_tiny_policy();
  // Expected chunks from one connection at a time (before the concurrent run; same model, same seeds).
  std::vector<std::vector<std::vector<float>>> expected(3);
  {
    RunningServer s(proto);
    for (int env = 0; env < 3; ++env) {
      PolicyClient c(s.client());
      expected[env] = client_episode(c, 9, env);
    }
  }
  // A window long enough that the three connections' plans share batched calls.
  RunningServer s(proto, PolicyServerOptions().api_key(kKey).batch_window_ms(50));
  std::vector<std::vector<std::vector<float>>> got(3);
  std::vector<std::string> errors(3);
  std::vector<std::thread> threads;
  for (int env = 0; env < 3; ++env)
    threads.emplace_back([&, env] {
      errors[env] = error_of([&] {
        PolicyClient c(s.client());
        got[env] = client_episode(c, 9, env);
      });
    });
  for (auto& t : threads) t.join();
  for (int env = 0; env < 3; ++env) {
    EXPECT_EQ(errors[env], "") << "client " << env;
    // Batched rows equal the one-at-a-time chunks up to float round-off.
    ASSERT_EQ(got[env].size(), expected[env].size()) << "client " << env;
    for (size_t k = 0; k < got[env].size(); ++k) {
      ASSERT_EQ(got[env][k].size(), expected[env][k].size());
      for (size_t j = 0; j < got[env][k].size(); ++j)
        ASSERT_NEAR(got[env][k][j], expected[env][k][j], 1e-4) << "client " << env << " chunk " << k << " value " << j;
    }
  }
  EXPECT_NE(expected[0], expected[1]);
  const ServerStats st = s.server.stats();
  EXPECT_EQ(st.errors, 0);
  EXPECT_EQ(st.planned_rows, 3 * 3);  // 3 plans per episode of 9 frames
  EXPECT_GE(st.largest_batch, 2) << st.plan_calls << " calls";
}

TEST(ServeServer, MetadataResetObserveInfer) {
  policy::Policy proto = test::serve_tiny_policy();
  RunningServer s(proto);
  PolicyClient c(s.client());
  const auto& m = c.metadata();
  EXPECT_EQ(m.policy, "memoryvam");
  EXPECT_TRUE(m.needs_every_frame);
  EXPECT_EQ(m.action_horizon, 8);
  EXPECT_EQ(m.replan_every, 4);
  EXPECT_EQ(m.image_height, 64);
  EXPECT_EQ(m.state_size, 8);
  EXPECT_EQ(m.instructions, std::vector<std::string>{kBowl});
  const auto o = c.observe(message(0));
  EXPECT_FALSE(o.has_actions);
  EXPECT_EQ(o.step, 1);
  const auto r = c.infer(message(1));
  EXPECT_TRUE(r.has_actions);
  EXPECT_EQ(r.horizon, 8);
  EXPECT_EQ(r.action_dim, 7);
  EXPECT_EQ(r.step, 2);
  EXPECT_GT(r.server_timing.at("infer_ms"), 0.0);
  EXPECT_GE(r.server_timing.at("queue_ms"), 0.0);
  const auto z = c.reset();
  EXPECT_TRUE(z.reset);
  EXPECT_EQ(z.step, 0);
}

TEST(ServeServer, ABadFrameClosesOnlyItsConnectionWith1011) {
  policy::Policy proto = test::serve_tiny_policy();
  RunningServer s(proto);
  PolicyClient good(s.client());
  good.observe(message(0));
  PolicyClient bad(s.client());
  const std::string e1 = error_of([&] { bad.send_raw(std::string("\xc1", 1)); });
  EXPECT_NE(e1.find("(close 1011): observation frame: not valid msgpack"), std::string::npos) << e1;
  PolicyClient wrong_size(s.client());
  wire::ObservationMessage m = message(0);
  m.image_height = m.image_width = 32;
  m.image.resize(32 * 32 * 3);
  const std::string e2 = error_of([&] { wrong_size.infer(m); });
  EXPECT_NE(e2.find("observation/image: shape [32, 32, 3] but this policy takes [64, 64, 3]"), std::string::npos) << e2;
  // The first connection's episode goes on where it was.
  EXPECT_EQ(good.infer(message(1)).step, 2);
  PolicyClient later(s.client());
  EXPECT_EQ(later.infer(message(0)).step, 1);
  EXPECT_EQ(s.server.stats().errors, 2);
}

TEST(ServeServer, AWrongKeyIsRefusedWith401AndHealthzNeedsNone) {
  policy::Policy proto = test::serve_tiny_policy();
  RunningServer s(proto);
  const std::string e = error_of([&] { PolicyClient c(s.client("wrong")); });
  EXPECT_NE(e.find("refused the handshake (401)"), std::string::npos) << e;
  const std::string none = error_of([&] { PolicyClient c(s.client("")); });
  EXPECT_NE(none.find("(401)"), std::string::npos) << none;
  EXPECT_EQ(s.server.stats().refused, 2);
  EXPECT_EQ(s.server.stats().connections, 0);
  EXPECT_EQ(http_get(s.server.port(), "/healthz"), (std::pair<int, std::string>{200, "OK\n"}));
  EXPECT_EQ(http_get(s.server.port(), "/other").first, 404);
}

TEST(ServeServer, StopDrainsAndClosesIdleConnectionsWith1001) {
  policy::Policy proto = test::serve_tiny_policy();
  // This client does not read while idle, so it cannot answer the close frame: the server waits for the close
  // handshake only as long as handshake_timeout_s.
  RunningServer s(proto, PolicyServerOptions().api_key(kKey).handshake_timeout_s(1.0));
  PolicyClient c(s.client());
  c.observe(message(0));
  s.stop();  // returns only once run() has returned
  const std::string e = error_of([&] { c.infer(message(1)); });
  // The connection is gone (broken pipe or close 1001, depending on timing); the close code itself is checked by
  // the end-to-end test with a client that keeps reading.
  EXPECT_FALSE(e.empty());
  EXPECT_EQ(s.server.stats().connections, 1);
}

TEST(ServeServer, NonLoopbackNeedsAllowRemote) {
  policy::Policy proto = test::serve_tiny_policy();
  const std::string e = error_of([&] { PolicyServer s(proto, PolicyServerOptions().host("0.0.0.0").port(0)); });
  EXPECT_NE(e.find("--allow-remote"), std::string::npos) << e;
  EXPECT_TRUE(is_loopback_host("127.0.0.1"));
  EXPECT_TRUE(is_loopback_host("::1"));
  EXPECT_TRUE(is_loopback_host("localhost"));
  EXPECT_FALSE(is_loopback_host("0.0.0.0"));
  EXPECT_FALSE(is_loopback_host("10.0.0.1"));
}

TEST(ServeServer, IdleConnectionsAndOversizedFramesAreClosed) {
  policy::Policy proto = test::serve_tiny_policy();
  wire::WireLimits limits;
  limits.max_message_bytes = 4096;  // an observation frame is ~12 kB
  RunningServer s(proto, PolicyServerOptions().api_key(kKey).idle_timeout_s(0.5).handshake_timeout_s(1.0).limits(limits));
  {
    PolicyClient big(s.client());
    const std::string e = error_of([&] { big.infer(message(0)); });
    // The WebSocket layer closes with 1009 (message too big) as soon as the frame header announces the size, so
    // the client sees either that close code or a broken pipe while it is still writing the frame.
    EXPECT_TRUE(e.find("close code 1009") != std::string::npos || e.find("sending the frame failed") != std::string::npos)
        << e;
  }
  PolicyClient idle(s.client());
  std::this_thread::sleep_for(std::chrono::milliseconds(2000));
  EXPECT_FALSE(error_of([&] { idle.reset(); }).empty());
  // The server itself is fine.
  PolicyClient fresh(s.client());
  EXPECT_EQ(fresh.reset().step, 0);
}
