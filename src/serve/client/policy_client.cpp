#include "memoryvam/serve/client/policy_client.h"

#include <chrono>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include "memoryvam/core/error.h"

namespace mvam::serve {

namespace beast = boost::beast;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

struct PolicyClient::Impl {
  net::io_context ioc;
  websocket::stream<beast::tcp_stream> ws{ioc};
  std::chrono::milliseconds timeout{60000};
  bool open = false;

  // Reads one frame; a text frame is the server's error message (openpi's convention).
  std::string read_frame() {
    beast::flat_buffer buf;
    beast::get_lowest_layer(ws).expires_after(timeout);
    beast::error_code ec;
    ws.read(buf, ec);
    if (ec) {
      open = false;
      const auto reason = ws.reason();
      throw Error("policy server closed the connection (" + ec.message() +
                  (reason.code != 0 ? ", close code " + std::to_string(reason.code) : "") + ")");
    }
    std::string frame = beast::buffers_to_string(buf.data());
    if (ws.got_text()) {
      // Read on to the close frame so that the server's close code is seen, then report its message.
      beast::flat_buffer rest;
      ws.read(rest, ec);
      open = false;
      const auto code = ws.reason().code;
      throw Error("policy server error" + (code != 0 ? " (close " + std::to_string(code) + ")" : std::string()) + ": " +
                  frame);
    }
    return frame;
  }
};

PolicyClient::PolicyClient(const PolicyClientOptions& options) : impl_(std::make_unique<Impl>()) {
  impl_->timeout = std::chrono::milliseconds(static_cast<int64_t>(options.timeout_s * 1000));
  const std::string where = options.host + ":" + std::to_string(options.port);
  try {
    tcp::resolver resolver(impl_->ioc);
    auto& stream = beast::get_lowest_layer(impl_->ws);
    stream.expires_after(impl_->timeout);
    stream.connect(resolver.resolve(options.host, std::to_string(options.port)));
    stream.socket().set_option(tcp::no_delay(true));
    impl_->ws.set_option(websocket::stream_base::decorator([key = options.api_key](websocket::request_type& req) {
      if (!key.empty()) req.set(beast::http::field::authorization, "Api-Key " + key);
    }));
    impl_->ws.read_message_max(1u << 30);
    // The asynchronous handshake, run to completion here: Beast's synchronous one leaves the response empty
    // when the server declines (so a 401 could not be told from any other refusal).
    websocket::response_type res;
    beast::error_code ec;
    impl_->ws.async_handshake(res, where, "/", [&ec](beast::error_code e) { ec = e; });
    impl_->ioc.run();
    impl_->ioc.restart();
    if (ec) {
      if (res.result_int() == 401)
        throw Error("policy server at " + where + " refused the handshake (401): missing or wrong API key; pass the "
                    "key the server was started with (--api-key-file)");
      throw Error("policy server at " + where + ": WebSocket handshake failed (" + ec.message() +
                  (res.result_int() ? ", HTTP " + std::to_string(res.result_int()) : "") + ")");
    }
    impl_->ws.binary(true);
    impl_->open = true;
    const std::string meta = impl_->read_frame();
    metadata_ = wire::decode_metadata(meta.data(), meta.size());
  } catch (const beast::system_error& e) {
    throw Error("cannot connect to the policy server at " + where + ": " + e.code().message() +
                " (is `memoryvam serve` running there?)");
  }
}

PolicyClient::~PolicyClient() {
  try {
    close();
  } catch (...) {
  }
}

void PolicyClient::close() {
  if (!impl_ || !impl_->open) return;
  impl_->open = false;
  beast::error_code ec;
  beast::get_lowest_layer(impl_->ws).expires_after(std::chrono::seconds(5));
  impl_->ws.close(websocket::close_code::normal, ec);
}

wire::PolicyReply PolicyClient::send_raw(const std::string& frame) {
  if (!impl_->open) throw Error("policy client: the connection is closed; create a new PolicyClient");
  beast::error_code ec;
  beast::get_lowest_layer(impl_->ws).expires_after(impl_->timeout);
  impl_->ws.binary(true);
  impl_->ws.write(net::buffer(frame), ec);
  if (ec) {
    impl_->open = false;
    throw Error("policy client: sending the frame failed (" + ec.message() + ")");
  }
  const std::string reply = impl_->read_frame();
  return wire::decode_reply(reply.data(), reply.size());
}

wire::PolicyReply PolicyClient::infer(wire::ObservationMessage observation) {
  observation.has_observation = true;
  observation.infer = true;
  return send_raw(wire::encode_observation(observation));
}

wire::PolicyReply PolicyClient::observe(wire::ObservationMessage observation) {
  observation.has_observation = true;
  observation.infer = false;
  return send_raw(wire::encode_observation(observation));
}

wire::PolicyReply PolicyClient::reset() {
  wire::ObservationMessage m;
  m.reset = true;
  m.has_observation = false;
  return send_raw(wire::encode_observation(m));
}

}  // namespace mvam::serve
