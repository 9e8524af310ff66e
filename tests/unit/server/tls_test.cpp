// The station's TLS (docs/api.md "TLS"): the self-signed identity tls.cpp makes (checked with
// OpenSSL as a client would: the chain verifies against the certificate, the name 127.0.0.1 is in
// it, the key file is 0600), the errors for pairs that must not be used, and WebServer with
// ServerOptions::tls over real loopback sockets with Beast's SSL client: HTTPS pages, the Secure
// cookie, WSS with the welcome and a forwarded message, plain HTTP to the TLS port refused, and
// the fingerprint the station prints equal to the one the client received.
#include <gtest/gtest.h>

#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <sys/stat.h>
#include <unistd.h>

#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>
#include <boost/beast/websocket/ssl.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "fake_station_api.hpp"
#include "telearm/server/tls.hpp"
#include "telearm/server/web_server.hpp"
#include "ws_test_client.hpp"

namespace {

namespace fs = std::filesystem;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
namespace ssl = net::ssl;
using tcp = net::ip::tcp;
using telearm::server::ServerOptions;
using telearm::server::TlsIdentity;
using telearm::server::WebServer;
using telearm::testing::FakeStationApi;
using telearm::testing::json;

const std::string kToken = "0123456789abcdef0123456789abcdef";

struct TempDir {
  TempDir() {
    static int n = 0;
    path = fs::temp_directory_path() / ("telearm_tls_test_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
  fs::path path;
};

unsigned mode_of(const fs::path& p) {
  struct stat st {};
  EXPECT_EQ(::stat(p.c_str(), &st), 0) << p;
  return st.st_mode & 0777U;
}

// The client side: a context that trusts exactly `cert_file` and checks the host name.
ssl::context trusting(const std::string& cert_file) {
  ssl::context ctx(ssl::context::tls_client);
  ctx.load_verify_file(cert_file);
  ctx.set_verify_mode(ssl::verify_peer);
  return ctx;
}

struct HttpsResult {
  unsigned status = 0;
  std::string body, set_cookie;
  std::string peer_fingerprint;  // SHA-256 of the certificate the server presented
  std::string error;             // non-empty: the handshake or the request failed
};

std::string fingerprint(X509* x) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned n = 0;
  X509_digest(x, EVP_sha256(), md, &n);
  std::string s;
  char b[4];
  for (unsigned i = 0; i < n; ++i) {
    std::snprintf(b, sizeof b, i ? ":%02X" : "%02X", md[i]);
    s += b;
  }
  return s;
}

HttpsResult https_get(ssl::context& ctx, unsigned short port, const std::string& target, const std::string& host = "127.0.0.1") {
  HttpsResult r;
  net::io_context ioc;
  beast::ssl_stream<beast::tcp_stream> s(ioc, ctx);
  beast::error_code ec;
  beast::get_lowest_layer(s).expires_after(std::chrono::seconds(10));
  beast::get_lowest_layer(s).connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port), ec);
  if (ec) return r.error = "connect: " + ec.message(), r;
  s.set_verify_callback(ssl::host_name_verification(host));
  s.handshake(ssl::stream_base::client, ec);
  if (ec) return r.error = "handshake: " + ec.message(), r;
  if (X509* x = SSL_get_peer_certificate(s.native_handle())) {
    r.peer_fingerprint = fingerprint(x);
    X509_free(x);
  }
  http::request<http::empty_body> req{http::verb::get, target, 11};
  req.set(http::field::host, host + ":" + std::to_string(port));
  http::write(s, req, ec);
  if (ec) return r.error = "write: " + ec.message(), r;
  beast::flat_buffer buf;
  http::response<http::string_body> res;
  http::read(s, buf, res, ec);
  if (ec) return r.error = "read: " + ec.message(), r;
  r.status = res.result_int();
  r.body = res.body();
  if (auto it = res.find(http::field::set_cookie); it != res.end()) r.set_cookie = std::string(it->value());
  return r;
}

struct TlsRig {
  explicit TlsRig(const fs::path& dir) {
    id = telearm::server::ensure_self_signed(dir.string(), {"127.0.0.1"});
    ServerOptions o;
    o.port = 0;
    o.token = kToken;
    o.tls = true;
    o.tls_cert_file = id.cert_file;
    o.tls_key_file = id.key_file;
    server = std::make_unique<WebServer>(o, station);
    port = server->start();
  }
  FakeStationApi station;
  TlsIdentity id;
  std::unique_ptr<WebServer> server;
  unsigned short port = 0;
};

TEST(TlsIdentity, SelfSignedPairIsMadeOnceWithAPrivateKeyAndReused) {
  TempDir d;
  const fs::path dir = d.path / "tls";
  const TlsIdentity a = telearm::server::ensure_self_signed(dir.string(), {"192.0.2.7", "station.example"});
  EXPECT_TRUE(a.created);
  EXPECT_EQ(mode_of(dir / "key.pem"), 0600U);
  EXPECT_EQ(mode_of(dir), 0700U);
  ASSERT_EQ(a.fingerprint_sha256.size(), 32U * 3 - 1);
  // OpenSSL as a client sees it: the certificate carries the names and the key is its key.
  std::FILE* f = std::fopen(a.cert_file.c_str(), "rb");
  ASSERT_NE(f, nullptr);
  X509* x = PEM_read_X509(f, nullptr, nullptr, nullptr);
  std::fclose(f);
  ASSERT_NE(x, nullptr);
  EXPECT_EQ(fingerprint(x), a.fingerprint_sha256);
  EXPECT_EQ(X509_check_host(x, "localhost", 0, 0, nullptr), 1);
  EXPECT_EQ(X509_check_host(x, "station.example", 0, 0, nullptr), 1);
  EXPECT_EQ(X509_check_host(x, "other.example", 0, 0, nullptr), 0);
  EXPECT_EQ(X509_check_ip_asc(x, "127.0.0.1", 0), 1);
  EXPECT_EQ(X509_check_ip_asc(x, "192.0.2.7", 0), 1);
  EXPECT_EQ(X509_check_ip_asc(x, "192.0.2.8", 0), 0);
  X509_free(x);
  // The second call reuses the pair, never makes a new one.
  const TlsIdentity b = telearm::server::ensure_self_signed(dir.string(), {});
  EXPECT_FALSE(b.created);
  EXPECT_EQ(b.fingerprint_sha256, a.fingerprint_sha256);
}

TEST(TlsIdentity, PairsThatMustNotBeUsedAreRefusedWithWhy) {
  TempDir d;
  const TlsIdentity a = telearm::server::ensure_self_signed((d.path / "a").string(), {});
  const TlsIdentity b = telearm::server::ensure_self_signed((d.path / "b").string(), {});
  auto error_of = [](const std::string& cert, const std::string& key) {
    try {
      telearm::server::load_identity(cert, key);
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_EQ(error_of(a.cert_file, a.key_file), "");
  EXPECT_NE(error_of(a.cert_file, b.key_file).find("does not belong to the certificate"), std::string::npos);
  fs::permissions(a.key_file, fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read | fs::perms::others_read);
  const std::string open_key = error_of(a.cert_file, a.key_file);
  EXPECT_NE(open_key.find("has mode 0644: expected 0600"), std::string::npos) << open_key;
  fs::permissions(a.key_file, fs::perms::owner_read | fs::perms::owner_write);
  const fs::path junk = d.path / "junk.pem";
  std::ofstream(junk) << "not a certificate\n";
  EXPECT_NE(error_of(junk.string(), a.key_file).find("is not a PEM certificate"), std::string::npos);
  EXPECT_NE(error_of((d.path / "missing.pem").string(), a.key_file).find("cannot read the certificate"), std::string::npos);
  fs::permissions(junk, fs::perms::owner_read | fs::perms::owner_write);
  EXPECT_NE(error_of(a.cert_file, junk.string()).find("is not a PEM private key"), std::string::npos);
  // Half a pair in the folder: refused, not silently replaced (the operator may have trusted it).
  fs::remove(b.key_file);
  try {
    telearm::server::ensure_self_signed((d.path / "b").string(), {});
    ADD_FAILURE() << "half a pair was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("cert.pem but no key.pem"), std::string::npos) << e.what();
  }
}

TEST(WebServerTls, PagesOverHttpsWithASecureCookieAndTheFingerprintTheStationPrints) {
  TempDir d;
  TlsRig rig(d.path);
  EXPECT_EQ(rig.server->url().rfind("https://127.0.0.1:", 0), 0U) << rig.server->url();
  auto ctx = trusting(rig.id.cert_file);
  const HttpsResult ok = https_get(ctx, rig.port, "/api/welcome?token=" + kToken);
  ASSERT_EQ(ok.error, "");
  EXPECT_EQ(ok.status, 200U);
  EXPECT_EQ(ok.peer_fingerprint, rig.id.fingerprint_sha256);
  EXPECT_NE(ok.set_cookie.find("; Secure"), std::string::npos) << ok.set_cookie;
  EXPECT_NE(ok.set_cookie.find("HttpOnly"), std::string::npos);
  EXPECT_NE(ok.set_cookie.find("SameSite=Strict"), std::string::npos);
  EXPECT_TRUE(json::parse(ok.body).value("server", json::object()).value("tls", false));
  const HttpsResult wrong = https_get(ctx, rig.port, "/api/welcome?token=ffffffffffffffffffffffffffffffff");
  ASSERT_EQ(wrong.error, "");
  EXPECT_EQ(wrong.status, 401U);
  // A client that does not trust the certificate (the default store) fails the handshake.
  ssl::context strict(ssl::context::tls_client);
  strict.set_default_verify_paths();
  strict.set_verify_mode(ssl::verify_peer);
  EXPECT_NE(https_get(strict, rig.port, "/").error.find("handshake"), std::string::npos);
  // A name the certificate does not carry fails host verification.
  EXPECT_NE(https_get(ctx, rig.port, "/", "203.0.113.9").error, "");
}

TEST(WebServerTls, PlainHttpToTheTlsPortGetsNothingAndIsCounted) {
  TempDir d;
  TlsRig rig(d.path);
  const auto before = rig.server->counters().tls_failures;
  unsigned status = 0;
  try {
    status = telearm::testing::http_get(rig.port, "/?token=" + kToken).status;
  } catch (const std::exception&) {
    // the connection closed without an HTTP answer
  }
  EXPECT_EQ(status, 0U);  // no HTTP answer in clear text
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  while (rig.server->counters().tls_failures == before && std::chrono::steady_clock::now() < end)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_GT(rig.server->counters().tls_failures, before);
  // The server is still serving TLS after it.
  auto ctx = trusting(rig.id.cert_file);
  EXPECT_EQ(https_get(ctx, rig.port, "/api/welcome?token=" + kToken).status, 200U);
}

// A WSS client over TLS trusting the rig's certificate, upgraded to /ws with `origin`; ec says how
// the upgrade went.
struct WssClient {
  WssClient(const TlsRig& rig, const std::string& origin_scheme, beast::error_code& ec) : ctx(trusting(rig.id.cert_file)), ws(ioc, ctx) {
    beast::get_lowest_layer(ws).expires_after(std::chrono::seconds(10));
    beast::get_lowest_layer(ws).connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), rig.port));
    ws.next_layer().set_verify_callback(ssl::host_name_verification("127.0.0.1"));
    ws.next_layer().handshake(ssl::stream_base::client);
    const std::string host = "127.0.0.1:" + std::to_string(rig.port);
    ws.set_option(websocket::stream_base::decorator([origin = origin_scheme + host](websocket::request_type& req) {
      req.set(http::field::origin, origin);
    }));
    ws.handshake(host, "/ws?token=" + kToken, ec);
  }
  ssl::context ctx;
  net::io_context ioc;
  websocket::stream<beast::ssl_stream<beast::tcp_stream>> ws;
};

TEST(WebServerTls, WssCarriesTheWelcomeAMessageAndItsReply) {
  TempDir d;
  TlsRig rig(d.path);
  beast::error_code ec;
  WssClient c(rig, "https://", ec);  // the page's own origin, as a browser sends it
  ASSERT_FALSE(ec) << ec.message();
  auto& ws = c.ws;
  beast::flat_buffer buf;
  ws.read(buf);
  const json welcome = json::parse(beast::buffers_to_string(buf.data()));
  EXPECT_EQ(welcome.value("type", ""), "welcome");
  buf.clear();
  ws.write(net::buffer(json({{"type", "lease"}, {"action", "take"}, {"id", 1}}).dump()));
  bool replied = false;
  for (int i = 0; i < 50 && !replied; ++i) {
    ws.read(buf);
    const json m = json::parse(beast::buffers_to_string(buf.data()));
    buf.clear();
    replied = m.contains("id") && m["id"] == 1;
    if (replied) {
      EXPECT_TRUE(m.value("ok", false)) << m.dump();
    }
  }
  EXPECT_TRUE(replied);
  ws.close(websocket::close_code::normal);
}

TEST(WebServerTls, AForeignOriginIsRefusedOverWssToo) {
  TempDir d;
  TlsRig rig(d.path);
  beast::error_code ec;
  WssClient c(rig, "http://", ec);  // the plain-HTTP origin of the same host is another origin
  // Declined (403; Beast 1.74 does not hand the refused response back), where the same request
  // with the https origin is accepted (WssCarriesTheWelcomeAMessageAndItsReply).
  EXPECT_EQ(ec, websocket::error::upgrade_declined) << ec.message();
}

}  // namespace
