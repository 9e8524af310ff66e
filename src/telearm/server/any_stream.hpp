// any_stream.hpp — internal to src/telearm/server: one connection's byte stream, plain TCP or TLS
// over TCP, chosen when the connection is accepted (ServerOptions::tls). Both sessions and the
// WebSocket stream run on it unchanged: it is an AsyncReadStream / AsyncWriteStream whose
// read_some / write_some go to the TLS stream or straight to the socket, and its next_layer() is
// the beast::tcp_stream either way, so timeouts (expires_after) and get_lowest_layer(...).close()
// work as they do on a plain stream. Moving it moves the TLS session with it (the WebSocket
// upgrade hands the whole stream over, not just the socket).
#pragma once

#include "telearm/server/http_util.hpp"

#include <boost/asio/ssl.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include <memory>
#include <optional>
#include <utility>

namespace telearm::server::detail {

// One completion handler type for every read and write AnyStream passes down: the TLS and TCP
// streams' operations are then instantiated once per buffer type, not once per Beast operation
// that reads or writes (that doubled the server's build time when TLS came). The handler runs on
// the stream's executor (the connection's strand) as before; what is lost is only Asio's
// allocator and continuation hints, and one small allocation per operation.
class ErasedIoHandler {
 public:
  template <class Handler>
  explicit ErasedIoHandler(Handler&& h) : impl_(std::make_unique<Impl<std::decay_t<Handler>>>(std::forward<Handler>(h))) {}
  void operator()(beast::error_code ec, std::size_t n) {
    auto impl = std::move(impl_);  // the handler may start the next operation, which makes a new one
    impl->call(ec, n);
  }

 private:
  struct Base {
    virtual ~Base() = default;
    virtual void call(beast::error_code ec, std::size_t n) = 0;
  };
  template <class H>
  struct Impl final : Base {
    explicit Impl(H&& x) : h(std::move(x)) {}
    explicit Impl(const H& x) : h(x) {}
    void call(beast::error_code ec, std::size_t n) override { h(ec, n); }
    H h;
  };
  std::unique_ptr<Base> impl_;
};

class AnyStream {
 public:
  using executor_type = beast::tcp_stream::executor_type;
  using next_layer_type = beast::tcp_stream;
  using lowest_layer_type = beast::tcp_stream;

  /// Plain TCP when `tls` is null, else a TLS server stream on `tls`'s context (handshake() first).
  AnyStream(tcp::socket&& socket, net::ssl::context* tls) {
    if (tls)
      tls_.emplace(beast::tcp_stream(std::move(socket)), *tls);
    else
      plain_.emplace(std::move(socket));
  }
  AnyStream(AnyStream&&) = default;
  AnyStream& operator=(AnyStream&&) = delete;  // (ssl_stream cannot be assigned; nothing needs to)

  bool is_tls() const { return tls_.has_value(); }
  executor_type get_executor() { return next_layer().get_executor(); }
  beast::tcp_stream& next_layer() { return tls_ ? tls_->next_layer() : *plain_; }
  beast::tcp_stream& lowest_layer() { return next_layer(); }
  tcp::socket& socket() { return next_layer().socket(); }

  /// The TLS server handshake (a no-op that completes at once on a plain stream).
  template <class Handler>
  void async_handshake(Handler&& h) {
    if (tls_) return tls_->async_handshake(net::ssl::stream_base::server, std::forward<Handler>(h));
    net::post(get_executor(), [h = std::forward<Handler>(h)]() mutable { h(beast::error_code{}); });
  }

  template <class MutableBufferSequence, class ReadHandler>
  BOOST_ASIO_INITFN_RESULT_TYPE(ReadHandler, void(beast::error_code, std::size_t))
  async_read_some(const MutableBufferSequence& buffers, ReadHandler&& handler) {
    return net::async_initiate<ReadHandler, void(beast::error_code, std::size_t)>(
        [this](auto&& h, const MutableBufferSequence& b) {
          ErasedIoHandler erased(std::move(h));
          if (tls_)
            tls_->async_read_some(b, std::move(erased));
          else
            plain_->async_read_some(b, std::move(erased));
        },
        handler, buffers);
  }

  template <class ConstBufferSequence, class WriteHandler>
  BOOST_ASIO_INITFN_RESULT_TYPE(WriteHandler, void(beast::error_code, std::size_t))
  async_write_some(const ConstBufferSequence& buffers, WriteHandler&& handler) {
    return net::async_initiate<WriteHandler, void(beast::error_code, std::size_t)>(
        [this](auto&& h, const ConstBufferSequence& b) {
          ErasedIoHandler erased(std::move(h));
          if (tls_)
            tls_->async_write_some(b, std::move(erased));
          else
            plain_->async_write_some(b, std::move(erased));
        },
        handler, buffers);
  }

  // The WebSocket close handshake's teardown (found by argument-dependent lookup): TLS sends its
  // close_notify first; a plain stream shuts the socket down.
  friend void teardown(beast::role_type role, AnyStream& s, beast::error_code& ec) {
    if (s.tls_)
      beast::teardown(role, *s.tls_, ec);
    else
      beast::teardown(role, *s.plain_, ec);
  }
  template <class TeardownHandler>
  friend void async_teardown(beast::role_type role, AnyStream& s, TeardownHandler&& handler) {
    if (s.tls_)
      beast::async_teardown(role, *s.tls_, std::forward<TeardownHandler>(handler));
    else
      beast::async_teardown(role, *s.plain_, std::forward<TeardownHandler>(handler));
  }

 private:
  std::optional<beast::tcp_stream> plain_;
  std::optional<beast::ssl_stream<beast::tcp_stream>> tls_;
};

}  // namespace telearm::server::detail
