// tls.hpp — the station's TLS identity (docs/api.md "TLS"): a certificate and key in PEM files,
// either the operator's (`telearm run --cert FILE --key FILE`) or a self-signed pair made on first
// use in the station's config folder, and the certificate's SHA-256 fingerprint that `telearm run`
// prints beside the link so the operator can check what the browser shows.
//
//   auto id = telearm::server::ensure_self_signed("/home/me/.config/telearm/tls", {"localhost", "192.168.1.5"});
//   // id.cert_file, id.key_file (mode 0600), id.fingerprint_sha256 = "3A:0F:...", id.created
//
// Errors are std::runtime_error naming the file and what was wrong (unreadable, not PEM, key not
// matching the certificate, a private key that others may read).
#pragma once

#include <string>
#include <vector>

namespace telearm::server {

struct TlsIdentity {
  std::string cert_file;           ///< PEM certificate (chain)
  std::string key_file;            ///< PEM private key
  std::string fingerprint_sha256;  ///< of the (first) certificate's DER: "AB:CD:..." (32 bytes)
  std::string subject;             ///< its subject, one line (e.g. "CN=telearm station")
  bool created = false;            ///< ensure_self_signed made it now
};

/// The pair in `dir` (cert.pem, key.pem), made if missing: an ECDSA P-256 key (written with mode
/// 0600, the folder 0700) and a self-signed certificate for `names` (DNS names and IP literals,
/// as subjectAltName; localhost, 127.0.0.1 and ::1 are always in it), valid for 397 days from an
/// hour ago. An existing pair is checked (see load_identity) and reused, never overwritten.
TlsIdentity ensure_self_signed(const std::string& dir, const std::vector<std::string>& names);

/// Reads and checks a certificate and key: both parse as PEM, the key belongs to the certificate,
/// the certificate has not expired, and the key file is not readable by group or others.
TlsIdentity load_identity(const std::string& cert_file, const std::string& key_file);

/// The station's config folder: $XDG_CONFIG_HOME/telearm, else ~/.config/telearm.
std::string default_config_dir();

}  // namespace telearm::server
