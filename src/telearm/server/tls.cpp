// tls.cpp — the station's certificate and key (tls.hpp), with OpenSSL's own API.
#include "telearm/server/tls.hpp"

#include <openssl/bn.h>
#include <openssl/ec.h>
#include <openssl/err.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <arpa/inet.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>

namespace telearm::server {

namespace {

namespace fs = std::filesystem;

template <class T, void (*F)(T*)>
struct Deleter {
  void operator()(T* p) const { F(p); }
};
using Pkey = std::unique_ptr<EVP_PKEY, Deleter<EVP_PKEY, EVP_PKEY_free>>;
using Cert = std::unique_ptr<X509, Deleter<X509, X509_free>>;
using Bignum = std::unique_ptr<BIGNUM, Deleter<BIGNUM, BN_free>>;
using Ext = std::unique_ptr<X509_EXTENSION, Deleter<X509_EXTENSION, X509_EXTENSION_free>>;

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};
using File = std::unique_ptr<std::FILE, FileCloser>;

// OpenSSL's queued errors as one line (and the queue emptied).
std::string ssl_errors() {
  std::string s;
  while (const unsigned long e = ERR_get_error()) {
    char buf[256];
    ERR_error_string_n(e, buf, sizeof buf);
    if (!s.empty()) s += "; ";
    s += buf;
  }
  return s.empty() ? std::string("no detail from OpenSSL") : s;
}

[[noreturn]] void fail(const std::string& what) { throw std::runtime_error("TLS: " + what); }

bool is_ip_literal(const std::string& n) {
  unsigned char buf[16];
  return inet_pton(AF_INET, n.c_str(), buf) == 1 || inet_pton(AF_INET6, n.c_str(), buf) == 1;
}

std::string fingerprint(X509* x) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  if (X509_digest(x, EVP_sha256(), md, &n) != 1) fail("cannot digest the certificate: " + ssl_errors());
  static const char* hex = "0123456789ABCDEF";
  std::string s;
  for (unsigned int i = 0; i < n; ++i) {
    if (i) s += ':';
    s += hex[md[i] >> 4U];
    s += hex[md[i] & 15U];
  }
  return s;
}

std::string subject_line(X509* x) {
  char buf[512];
  X509_NAME_oneline(X509_get_subject_name(x), buf, sizeof buf);
  return buf;
}

File open_read(const std::string& path, const char* what) {
  File f(std::fopen(path.c_str(), "rb"));
  if (!f) fail(std::string("cannot read the ") + what + " '" + path + "': " + std::strerror(errno));
  return f;
}

// Writes `write(FILE*)` to path, created new with `mode` (never following or reusing a file).
template <class Write>
void write_new(const std::string& path, mode_t mode, Write write) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC | O_NOFOLLOW, mode);
  if (fd < 0) fail("cannot create '" + path + "': " + std::strerror(errno));
  File f(::fdopen(fd, "wb"));
  if (!f) {
    ::close(fd);
    fail("cannot open '" + path + "' for writing");
  }
  if (!write(f.get()) || std::fflush(f.get()) != 0 || ::fsync(fd) != 0) {
    f.reset();
    ::unlink(path.c_str());
    fail("cannot write '" + path + "': " + ssl_errors());
  }
}

void add_ext(X509* x, int nid, const std::string& value) {
  X509V3_CTX ctx;
  X509V3_set_ctx_nodb(&ctx);
  X509V3_set_ctx(&ctx, x, x, nullptr, nullptr, 0);
  Ext e(X509V3_EXT_conf_nid(nullptr, &ctx, nid, value.c_str()));
  if (!e || X509_add_ext(x, e.get(), -1) != 1) fail("cannot add the extension '" + value + "': " + ssl_errors());
}

}  // namespace

std::string default_config_dir() {
  if (const char* xdg = std::getenv("XDG_CONFIG_HOME"); xdg && *xdg) return std::string(xdg) + "/telearm";
  if (const char* home = std::getenv("HOME"); home && *home) return std::string(home) + "/.config/telearm";
  return "telearm-config";
}

TlsIdentity load_identity(const std::string& cert_file, const std::string& key_file) {
  struct stat st {};
  if (::stat(key_file.c_str(), &st) != 0) fail("cannot read the private key '" + key_file + "': " + std::strerror(errno));
  if ((st.st_mode & (S_IRWXG | S_IRWXO)) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof mode, "%04o", static_cast<unsigned>(st.st_mode & 07777U));
    fail("the private key '" + key_file + "' has mode " + mode + ": expected 0600 or stricter (chmod 600 '" + key_file + "')");
  }
  File cf = open_read(cert_file, "certificate");
  Cert cert(PEM_read_X509(cf.get(), nullptr, nullptr, nullptr));
  if (!cert) fail("'" + cert_file + "' is not a PEM certificate: " + ssl_errors());
  File kf = open_read(key_file, "private key");
  Pkey key(PEM_read_PrivateKey(kf.get(), nullptr, nullptr, nullptr));
  if (!key) fail("'" + key_file + "' is not a PEM private key (or it is encrypted): " + ssl_errors());
  if (X509_check_private_key(cert.get(), key.get()) != 1)
    fail("the private key '" + key_file + "' does not belong to the certificate '" + cert_file + "'");
  if (X509_cmp_current_time(X509_get0_notAfter(cert.get())) <= 0) fail("the certificate '" + cert_file + "' has expired");
  TlsIdentity id;
  id.cert_file = cert_file;
  id.key_file = key_file;
  id.fingerprint_sha256 = fingerprint(cert.get());
  id.subject = subject_line(cert.get());
  return id;
}

TlsIdentity ensure_self_signed(const std::string& dir, const std::vector<std::string>& names) {
  const std::string cert_file = dir + "/cert.pem", key_file = dir + "/key.pem";
  std::error_code ec;
  const bool have_cert = fs::exists(cert_file, ec), have_key = fs::exists(key_file, ec);
  if (have_cert && have_key) return load_identity(cert_file, key_file);
  if (have_cert != have_key)
    fail("'" + dir + "' holds " + (have_cert ? "cert.pem but no key.pem" : "key.pem but no cert.pem") +
         ": remove it to have a new pair made, or give --cert and --key");
  fs::create_directories(dir, ec);
  if (ec) fail("cannot create '" + dir + "': " + ec.message());
  ::chmod(dir.c_str(), 0700);

  Pkey key(EVP_EC_gen("P-256"));
  if (!key) fail("cannot make an EC P-256 key: " + ssl_errors());
  Cert x(X509_new());
  if (!x || X509_set_version(x.get(), 2) != 1) fail("cannot make a certificate: " + ssl_errors());
  Bignum serial(BN_new());
  if (!serial || BN_rand(serial.get(), 127, BN_RAND_TOP_ANY, BN_RAND_BOTTOM_ANY) != 1 ||
      !BN_to_ASN1_INTEGER(serial.get(), X509_get_serialNumber(x.get())))
    fail("cannot draw a serial number: " + ssl_errors());
  X509_gmtime_adj(X509_getm_notBefore(x.get()), -3600);
  X509_gmtime_adj(X509_getm_notAfter(x.get()), 397L * 24 * 3600);
  X509_set_pubkey(x.get(), key.get());
  X509_NAME* name = X509_get_subject_name(x.get());
  X509_NAME_add_entry_by_txt(name, "O", MBSTRING_ASC, reinterpret_cast<const unsigned char*>("telearm"), -1, -1, 0);
  X509_NAME_add_entry_by_txt(name, "CN", MBSTRING_ASC, reinterpret_cast<const unsigned char*>("telearm station"), -1, -1, 0);
  X509_set_issuer_name(x.get(), name);
  std::string san = "DNS:localhost,IP:127.0.0.1,IP:::1";
  for (const std::string& n : names) {
    if (n.empty() || n == "localhost" || n == "127.0.0.1" || n == "::1" || n == "0.0.0.0" || n == "::") continue;
    if (n.find_first_of(", \t\r\n") != std::string::npos) continue;
    san += (is_ip_literal(n) ? ",IP:" : ",DNS:") + n;
  }
  add_ext(x.get(), NID_subject_alt_name, san);
  add_ext(x.get(), NID_basic_constraints, "critical,CA:FALSE");
  add_ext(x.get(), NID_key_usage, "critical,digitalSignature");
  add_ext(x.get(), NID_ext_key_usage, "serverAuth");
  if (X509_sign(x.get(), key.get(), EVP_sha256()) <= 0) fail("cannot sign the certificate: " + ssl_errors());

  write_new(key_file, 0600, [&](std::FILE* f) { return PEM_write_PrivateKey(f, key.get(), nullptr, nullptr, 0, nullptr, nullptr) == 1; });
  try {
    write_new(cert_file, 0644, [&](std::FILE* f) { return PEM_write_X509(f, x.get()) == 1; });
  } catch (...) {
    ::unlink(key_file.c_str());  // never a key without its certificate
    throw;
  }
  TlsIdentity id = load_identity(cert_file, key_file);
  id.created = true;
  return id;
}

}  // namespace telearm::server
