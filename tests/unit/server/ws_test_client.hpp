// Test clients for the server over real loopback sockets: a blocking HTTP GET, and a WebSocket
// client that reads on its own io_context thread and collects every message for the test to wait on.
#pragma once

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace telearm::testing {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using json = nlohmann::json;
using Headers = std::vector<std::pair<std::string, std::string>>;

inline std::string host_header(unsigned short port) { return "127.0.0.1:" + std::to_string(port); }

struct HttpResult {
  unsigned status = 0;
  std::string body;
  std::string content_type;
  std::string set_cookie;
};

inline HttpResult http_get(unsigned short port, const std::string& target, const Headers& headers = {}) {
  net::io_context ioc;
  beast::tcp_stream s(ioc);
  s.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port));
  http::request<http::empty_body> req{http::verb::get, target, 11};
  req.set(http::field::host, host_header(port));
  for (const auto& [k, v] : headers) req.set(k, v);
  http::write(s, req);
  beast::flat_buffer buf;
  http::response<http::string_body> res;
  http::read(s, buf, res);
  HttpResult r;
  r.status = res.result_int();
  r.body = res.body();
  if (auto it = res.find(http::field::content_type); it != res.end()) r.content_type = std::string(it->value());
  if (auto it = res.find(http::field::set_cookie); it != res.end()) r.set_cookie = std::string(it->value());
  beast::error_code ec;
  s.socket().shutdown(tcp::socket::shutdown_both, ec);
  return r;
}

// The status a WebSocket upgrade request gets (101 when accepted).
inline unsigned upgrade_status(unsigned short port, const std::string& target, Headers headers) {
  headers.emplace_back("Connection", "Upgrade");
  headers.emplace_back("Upgrade", "websocket");
  headers.emplace_back("Sec-WebSocket-Version", "13");
  headers.emplace_back("Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ==");
  return http_get(port, target, headers).status;
}

class WsClient {
 public:
  bool parse_big = false;  ///< parse messages over 8 KiB too (else they arrive as {"type":"big"})

  /// Connects and upgrades; returns 101 on success, else the HTTP status of the refusal (0 = I/O error).
  unsigned connect(unsigned short port, const std::string& target, const Headers& headers = {}) {
    beast::get_lowest_layer(ws_).connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port));
    ws_.set_option(websocket::stream_base::decorator([headers](websocket::request_type& req) {
      for (const auto& [k, v] : headers) req.set(k, v);
    }));
    websocket::response_type res;
    beast::error_code ec;
    ws_.handshake(res, host_header(port), target, ec);
    // Beast 1.74's handshake does not fill `res` when the upgrade is declined: ask again plainly.
    if (ec == websocket::error::upgrade_declined) return upgrade_status(port, target, headers);
    if (ec) return 0;
    ws_.read_message_max(0);
    connected_ = true;
    do_read();
    thread_ = std::thread([this] { ioc_.run(); });
    return 101;
  }

  ~WsClient() {
    net::post(ioc_, [this] {
      beast::error_code ec;
      beast::get_lowest_layer(ws_).socket().close(ec);
    });
    work_.reset();
    if (thread_.joinable()) thread_.join();
  }

  void send_text(std::string text) {
    net::post(ioc_, [this, text = std::move(text)]() mutable {
      out_.push_back(std::move(text));
      if (out_.size() == 1) write_next();
    });
  }
  void send(const json& j) { send_text(j.dump()); }

  /// The first received message (not yet taken) that satisfies `pred`, removed from the inbox.
  std::optional<json> wait_for(const std::function<bool(const json&)>& pred, std::chrono::milliseconds timeout = std::chrono::milliseconds(2000)) {
    std::unique_lock lk(mu_);
    std::optional<json> found;
    cv_.wait_for(lk, timeout, [&] {
      for (auto it = inbox_.begin(); it != inbox_.end(); ++it)
        if (pred(*it)) {
          found = std::move(*it);
          inbox_.erase(it);
          return true;
        }
      return false;
    });
    return found;
  }
  std::optional<json> wait_type(const std::string& type, std::chrono::milliseconds timeout = std::chrono::milliseconds(2000)) {
    return wait_for([&](const json& j) { return j.value("type", "") == type; }, timeout);
  }
  std::optional<json> wait_reply(const json& id, std::chrono::milliseconds timeout = std::chrono::milliseconds(2000)) {
    return wait_for([&](const json& j) { return j.value("type", "") == "reply" && j.contains("id") && j["id"] == id; }, timeout);
  }
  std::size_t count(const std::function<bool(const json&)>& pred) {
    std::lock_guard lk(mu_);
    std::size_t n = 0;
    for (const auto& j : inbox_) n += pred(j) ? 1 : 0;
    return n;
  }
  std::size_t count_type(const std::string& type) {
    return count([&](const json& j) { return j.value("type", "") == type; });
  }
  void clear() {
    std::lock_guard lk(mu_);
    inbox_.clear();
  }
  bool wait_closed(std::chrono::milliseconds timeout) {
    std::unique_lock lk(mu_);
    return cv_.wait_for(lk, timeout, [&] { return closed_; });
  }
  bool closed() {
    std::lock_guard lk(mu_);
    return closed_;
  }
  std::string close_reason() {
    std::lock_guard lk(mu_);
    return close_reason_;
  }

 private:
  void do_read() {
    ws_.async_read(buf_, [this](beast::error_code ec, std::size_t n) {
      std::lock_guard lk(mu_);
      if (ec) {
        closed_ = true;
        close_reason_ = std::string(ws_.reason().reason.c_str());
        cv_.notify_all();
        return;
      }
      // Big states are not parsed (keeps the slow-client test cheap under ASan) unless asked.
      if (n > 8192 && !parse_big) {
        inbox_.push_back(json{{"type", "big"}, {"bytes", n}});
      } else {
        json j = json::parse(beast::buffers_to_string(buf_.data()), nullptr, false);
        inbox_.push_back(std::move(j));
      }
      buf_.consume(buf_.size());
      cv_.notify_all();
      do_read();
    });
  }
  void write_next() {
    ws_.async_write(net::buffer(out_.front()), [this](beast::error_code ec, std::size_t) {
      out_.pop_front();
      if (!ec && !out_.empty()) write_next();
    });
  }

  net::io_context ioc_;
  std::optional<net::executor_work_guard<net::io_context::executor_type>> work_{net::make_work_guard(ioc_)};
  websocket::stream<beast::tcp_stream> ws_{ioc_};
  beast::flat_buffer buf_;
  std::deque<std::string> out_;
  std::thread thread_;
  bool connected_ = false;
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<json> inbox_;
  bool closed_ = false;
  std::string close_reason_;
};

}  // namespace telearm::testing
