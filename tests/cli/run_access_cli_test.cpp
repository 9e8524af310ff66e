// `telearm run` and what reaches it over the network (docs/api.md "TLS"): plain HTTP on a public
// address needs --insecure-http; --tls makes a self-signed pair once and prints its fingerprint,
// which the openssl command computes the same from the file and curl sees on the wire, trusting
// only that certificate; --cert/--key use the operator's pair; bad combinations say why.
#include "process_helpers.hpp"
#include "run_command.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <sys/stat.h>

#include <filesystem>
#include <sstream>
#include <string>

namespace {

namespace fs = std::filesystem;
using telearm::testing::Background;
using telearm::testing::run_command;
using telearm::testing::run_command_env;

fs::path temp_dir(const std::string& tag) {
  const fs::path d = fs::temp_directory_path() / ("telearm_run_access_" + std::to_string(::getpid()) + "_" + tag);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string run_args(const fs::path& d) {
  return std::string(TELEARM_CLI) + " run --robot sim --port 0 --calibration builtin --db " + (d / "r.sqlite").string() +
         " --web-dir " + (d / "noweb").string();
}

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  return s;
}

TEST(RunAccess, PlainHttpOnAPublicAddressNeedsInsecureHttp) {
  const fs::path d = temp_dir("plain");
  auto r = run_command_env("", run_args(d) + " --listen 0.0.0.0");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not a loopback address"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--tls"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--insecure-http"), std::string::npos) << r.err;
  // Loopback needs nothing; a public address with the explicit flag starts, and says what it means.
  Background insecure(run_args(d) + " --listen 0.0.0.0 --insecure-http", (d / "err.txt").string());
  const std::string link = insecure.read_line(std::chrono::seconds(30));
  EXPECT_EQ(link.rfind("http://127.0.0.1:", 0), 0U) << link;
  std::string rest;
  while (rest.find("Ctrl-C") == std::string::npos) {  // the lines for people end with the one naming Ctrl-C
    const std::string l = insecure.read_line(std::chrono::seconds(10));
    if (l.empty()) break;
    rest += l + "\n";
  }
  EXPECT_NE(rest.find("WARNING plain HTTP on 0.0.0.0"), std::string::npos) << rest;
  EXPECT_EQ(insecure.stop(), 0);
  fs::remove_all(d);
}

TEST(RunAccess, BadTlsOptionsSayWhy) {
  const fs::path d = temp_dir("bad");
  auto r = run_command_env("", run_args(d) + " --cert " + (d / "c.pem").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("give both"), std::string::npos) << r.err;
  r = run_command_env("", run_args(d) + " --tls --insecure-http");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not with --tls"), std::string::npos) << r.err;
  // The camera's bad input is refused before anything starts, naming what was expected.
  r = run_command_env("", run_args(d) + " --camera rtsp://cam.example/stream");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("lavfi:"), std::string::npos) << r.err;
  r = run_command_env("", run_args(d) + " --camera lavfi:testsrc2 --camera-fps 100");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--camera-fps: expected 1..30, got 100"), std::string::npos) << r.err;
  r = run_command_env("", run_args(d) + " --cert /nonexistent/c.pem --key /nonexistent/k.pem");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("/nonexistent/k.pem"), std::string::npos) << r.err;
  fs::remove_all(d);
}

// The input devices' options (docs/input.md): each malformed one is refused before anything
// starts, naming the option, what was expected and what came; a device that cannot be opened
// stops the start with its path.
TEST(RunInput, BadLeaderAndImuOptionsSayWhatWasExpected) {
  const fs::path d = temp_dir("input");
  const std::pair<std::string, std::string> cases[] = {
      {"--leader bogus", "--leader: expected avrsim, serial:DEV, feetech:DEV or dynamixel:DEV, got 'bogus'"},
      {"--leader serial:", "--leader serial:: expected a device after the colon"},
      {"--imu /dev/x", "--imu: expected serial:DEV[@BAUD], got '/dev/x'"},
      {"--imu serial:/dev/x@fast", "expected a baud rate after '@', got 'fast'"},
      {"--leader-ids 1", "need --leader"},
      {"--leader feetech:/dev/x --leader-ids 1,300", "--leader-ids: expected servo ids 0..252 separated by commas, got '1,300'"},
      {"--leader avrsim --leader-calibration /nonexistent/leader.json", "--leader-calibration: "},
      {"--leader serial:/nonexistent/tty", "/nonexistent/tty"},
      {"--imu serial:/nonexistent/imu", "/nonexistent/imu"},
      {"--imu serial:/dev/x --imu-frame enu", "--imu-frame: expected auto, zup or ned, got 'enu'"},
      {"--imu serial:/dev/x --imu-heading north", "--imu-heading: expected engage or degrees -360..360, got 'north'"},
      {"--imu serial:/dev/x --imu-heading 400", "--imu-heading: expected engage or degrees -360..360, got '400'"},
      {"--imu-frame ned", "--imu-frame and --imu-heading need --imu"},
  };
  for (const auto& [args, want] : cases) {
    const auto r = run_command_env("", run_args(d) + " " + args);
    EXPECT_NE(r.exit_code, 0) << args;
    EXPECT_NE(r.err.find(want), std::string::npos) << args << ": " << r.err;
    EXPECT_EQ(r.out.find("http://"), std::string::npos) << args << ": the station started: " << r.out;
  }
  fs::remove_all(d);
}

TEST(RunInput, TheSimulatedLeaderStartsWithTheStationAndSaysHowToMoveIt) {
#ifndef TELEARM_TEST_LEADER_FIRMWARE
  GTEST_SKIP() << "this tree does not build the leader firmware (TELEARM_BUILD_FIRMWARE off: the sanitizer tree); the Release tree runs it";
#endif
  const fs::path d = temp_dir("leader");
  Background st(run_args(d) + " --leader avrsim", (d / "err.txt").string());
  const std::string link = st.read_line(std::chrono::seconds(30));
  ASSERT_EQ(link.rfind("http://127.0.0.1:", 0), 0U) << link << telearm::testing::slurp(d / "err.txt");
  EXPECT_NE(telearm::testing::slurp(d / "err.txt").find("simulated leader arm: set its pots with lines 'adc CH MILLIVOLTS' on "), std::string::npos)
      << telearm::testing::slurp(d / "err.txt");
  EXPECT_EQ(st.stop(), 0);
  fs::remove_all(d);
}

// `--leader feetech:PTY` as a user gives it, against six emulated STS3215 (telearm-bussim): the
// command line's ids and joint count reach the bus leader, which streams (its torque-off write
// is checked against the emulator in telearm_bus_leader_tests); the follower engages on it
// (relative mapping) and the last state says so.
TEST(RunInput, AFeetechLeaderOnTheEmulatorIsOpenedAndEngaged) {
  const fs::path d = temp_dir("busleader");
  Background bus(std::string(TELEARM_BUSSIM_EXE) + " --protocol feetech --ids 1,2,3,4,5,6 --control-pty " + (d / "ctl").string(),
                 (d / "bussim.txt").string());
  const std::string ready = bus.read_line(std::chrono::seconds(10));
  const auto j = nlohmann::json::parse(ready, nullptr, false);
  ASSERT_TRUE(j.is_object() && j.contains("pty")) << ready << telearm::testing::slurp(d / "bussim.txt");
  const std::string script =
      "{\"type\":\"arm\"}\n{\"type\":\"input_select\",\"source\":\"leader\",\"mapping\":\"relative\"}\n"
      "{\"type\":\"wait\",\"s\":0.5}\n{\"type\":\"clutch\",\"engaged\":true}\n{\"type\":\"wait\",\"s\":0.3}\n";
  const auto r = run_command("script --robot sim --calibration builtin --state-hz 0 --leader feetech:" + j["pty"].get<std::string>(), script);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.out.find("\"ok\":false"), std::string::npos) << r.out;
  // The last state line: the leader drives, engaged, with samples.
  std::string last;
  std::istringstream lines(r.out);
  for (std::string l; std::getline(lines, l);)
    if (l.find("\"type\":\"state\"") != std::string::npos) last = l;
  const auto st = nlohmann::json::parse(last, nullptr, false);
  ASSERT_TRUE(st.is_object()) << r.out;
  EXPECT_EQ(st["input"]["source"], "leader") << last;
  EXPECT_EQ(st["input"]["engaged"], true) << last;
  EXPECT_EQ(st["input"]["mapping"], "relative") << last;
  bool sampled = false;
  for (const auto& src : st["input"]["sources"])
    if (src["name"] == "leader") sampled = src.value("samples", 0) > 50;
  EXPECT_TRUE(sampled) << last;
  EXPECT_EQ(bus.stop(), 0);
  fs::remove_all(d);
}

TEST(RunAccess, TlsOnAllInterfacesWithTheSelfSignedPairAndItsPrintedFingerprint) {
  const fs::path d = temp_dir("tls");
  const fs::path tls_dir = d / "tls";
  std::string fingerprint_printed;
  for (int start = 0; start < 2; ++start) {  // the second start reuses the pair
    Background st(run_args(d) + " --tls --listen 0.0.0.0 --tls-dir " + tls_dir.string(), (d / "err.txt").string());
    const std::string link = st.read_line(std::chrono::seconds(30));
    ASSERT_EQ(link.rfind("https://127.0.0.1:", 0), 0U) << link << telearm::testing::slurp(d / "err.txt");
    const std::string info = st.read_line(std::chrono::seconds(10));
    const auto at = info.find("SHA-256 ");
    ASSERT_NE(at, std::string::npos) << info;
    const std::string fp = info.substr(at + 8, 95);
    EXPECT_EQ(info.find(", made now") != std::string::npos, start == 0) << info;
    if (start == 0) fingerprint_printed = fp;
    EXPECT_EQ(fp, fingerprint_printed);
    // The token is in the link alone: not in the lines for people, not on stderr.
    const std::string token = link.substr(link.find("token=") + 6);
    EXPECT_EQ(info.find(token), std::string::npos);

    // openssl computes the same fingerprint from the file.
    const auto x = run_command_env("", "openssl x509 -noout -fingerprint -sha256 -in " + (tls_dir / "cert.pem").string());
    ASSERT_EQ(x.exit_code, 0) << x.err;
    EXPECT_EQ(trim(x.out.substr(x.out.find('=') + 1)), fp);
    struct stat key {};
    ASSERT_EQ(::stat((tls_dir / "key.pem").c_str(), &key), 0);
    EXPECT_EQ(key.st_mode & 0777U, 0600U);

    // curl trusting only that certificate: the page, and its Secure cookie; the token checked.
    const std::string url = link;
    const auto ok = run_command_env("", "curl -sS --max-time 10 --cacert " + (tls_dir / "cert.pem").string() +
                                            " -D - -o /dev/null '" + url + "'");
    EXPECT_EQ(ok.exit_code, 0) << ok.err;
    EXPECT_NE(ok.out.find(" 200"), std::string::npos) << ok.out;
    EXPECT_NE(ok.out.find("; Secure; HttpOnly; SameSite=Strict"), std::string::npos) << ok.out;
    const std::string base = url.substr(0, url.find("/?token="));
    const auto no_token = run_command_env("", "curl -sS --max-time 10 --cacert " + (tls_dir / "cert.pem").string() +
                                                  " -o /dev/null -w '%{http_code}' '" + base + "/'");
    EXPECT_EQ(no_token.out, "401");
    // Plain HTTP to the same port gets no page.
    const auto plain = run_command_env("", "curl -sS --max-time 10 -o /dev/null -w '%{http_code}' 'http://" + base.substr(8) + "/?token=" + token + "'");
    EXPECT_NE(plain.exit_code, 0);
    EXPECT_EQ(plain.out, "000");
    EXPECT_EQ(st.stop(), 0);
    EXPECT_EQ(telearm::testing::slurp(d / "err.txt").find(token), std::string::npos);
  }
  fs::remove_all(d);
}

TEST(RunAccess, TheOperatorsOwnCertificateIsUsedAsGiven) {
  const fs::path d = temp_dir("own");
  // A pair made with the openssl command (an RSA key, another subject), as an operator's would be.
  const auto made = run_command_env("", "openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=operator.example "
                                        "-addext subjectAltName=IP:127.0.0.1 -keyout " +
                                            (d / "k.pem").string() + " -out " + (d / "c.pem").string() + " 2>/dev/null");
  ASSERT_EQ(made.exit_code, 0) << made.err;
  fs::permissions(d / "k.pem", fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read);
  auto r = run_command_env("", run_args(d) + " --cert " + (d / "c.pem").string() + " --key " + (d / "k.pem").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("expected 0600"), std::string::npos) << r.err;
  fs::permissions(d / "k.pem", fs::perms::owner_read | fs::perms::owner_write);
  Background st(run_args(d) + " --cert " + (d / "c.pem").string() + " --key " + (d / "k.pem").string(), (d / "err.txt").string());
  const std::string link = st.read_line(std::chrono::seconds(30));
  ASSERT_EQ(link.rfind("https://127.0.0.1:", 0), 0U) << link << telearm::testing::slurp(d / "err.txt");
  const std::string info = st.read_line(std::chrono::seconds(10));
  EXPECT_NE(info.find("CN=operator.example"), std::string::npos) << info;
  EXPECT_EQ(info.find("made now"), std::string::npos) << info;
  const auto ok = run_command_env("", "curl -sS --max-time 10 --cacert " + (d / "c.pem").string() + " -o /dev/null -w '%{http_code}' '" + link + "'");
  EXPECT_EQ(ok.out, "200") << ok.err;
  EXPECT_EQ(st.stop(), 0);
  fs::remove_all(d);
}

}  // namespace
