// cmake --install into a DESTDIR, and the .deb (CPack), run from where they put telearm: the
// installed binary must find its UI, models, firmware and simulator under the prefix (never in
// this build tree), answer --version and fk, and serve the installed UI from telearm run.
// run_command.hpp's run_command() is for the build tree's telearm; this suite runs only the
// installed ones (run_command_env with their paths).
#define TELEARM_CLI "/nonexistent/not-the-build-tree-telearm"
#include "process_helpers.hpp"
#include "run_command.hpp"

#include "telearm/kinematics/forward_kinematics.hpp"
#include "telearm/model/urdf_import.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <sstream>
#include <vector>

#include <unistd.h>

namespace telearm::testing {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;

class Installed : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("telearm_install_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    install_ = run_command_env("DESTDIR=" + (root_ / "dest").string() + " ",
                               std::string(TELEARM_TEST_CMAKE) + " --install " + TELEARM_TEST_BUILD_DIR + " --prefix /usr");
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }
  void SetUp() override { ASSERT_EQ(install_.exit_code, 0) << install_.out << install_.err; }

  static fs::path prefix() { return root_ / "dest" / "usr"; }
  static std::string telearm() { return (prefix() / "bin" / "telearm").string(); }
  // Its own data folder: never the developer's recordings or calibrations.
  static std::string env() { return "XDG_DATA_HOME=" + (root_ / "data").string() + " "; }

  static fs::path root_;
  static CommandResult install_;
};
fs::path Installed::root_;
CommandResult Installed::install_;

TEST_F(Installed, TheLayoutIsTheGnuOne) {
  for (const char* f : {"bin/telearm", "bin/telearm-avrsim", "bin/telearm-bussim", "share/telearm/web/index.html",
                        "share/telearm/firmware/telearm_fw.elf", "share/telearm/firmware/telearm_fw.hex",
                        "share/telearm/models/so101/so101_new_calib.urdf", "share/telearm/models/so101/LICENSE", "share/doc/telearm/README.md",
                        "share/doc/telearm/docs/api.md", "lib/udev/rules.d/60-telearm.rules"})
    EXPECT_TRUE(fs::is_regular_file(prefix() / f)) << f;
  EXPECT_EQ(slurp(prefix() / "share/telearm/web/index.html"), slurp(fs::path(TELEARM_TEST_WEB_DIR) / "index.html"));
  EXPECT_EQ(slurp(prefix() / "share/telearm/firmware/telearm_fw.hex"), slurp(TELEARM_TEST_FIRMWARE_HEX));
  // Every mesh the so101 URDF names is there.
  std::size_t meshes = 0;
  for (const auto& e : fs::recursive_directory_iterator(prefix() / "share/telearm/models/so101/assets")) meshes += e.path().extension() == ".stl";
  EXPECT_GT(meshes, 5u);
}

TEST_F(Installed, VersionAndFkRunFromThePrefix) {
  const auto v = run_command_env(env(), telearm() + " --version");
  ASSERT_EQ(v.exit_code, 0) << v.err;
  EXPECT_EQ(v.out, "telearm " TELEARM_TEST_VERSION "\n");
  // so101 is a URDF under share/telearm/models: the installed CLI's pose against the source's
  // model file computed here.
  const auto fk = run_command_env(env(), telearm() + " fk --model so101 --deg 10 -20 30 40 50 --json");
  ASSERT_EQ(fk.exit_code, 0) << fk.err;
  const json j = json::parse(fk.out);
  const RobotModel m = load_urdf_model(std::string(TELEARM_TEST_SOURCE_DIR) + "/models/so101/so101_new_calib.urdf");
  const std::vector<double> q = {10 * M_PI / 180, -20 * M_PI / 180, 30 * M_PI / 180, 40 * M_PI / 180, 50 * M_PI / 180};
  const Eigen::Isometry3d T = tool_pose(m, q);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(j["position_mm"][i].get<double>(), T.translation()[i], 1e-9) << fk.out;
  // The same file is in the source tree: break the installed copy, and fk must trip over it.
  const fs::path urdf = prefix() / "share/telearm/models/so101/so101_new_calib.urdf";
  const std::string original = slurp(urdf);
  write_file(urdf, "not a URDF");
  const auto broken = run_command_env(env(), telearm() + " fk --model so101 --deg 0 0 0 0 0 --json");
  write_file(urdf, original);
  EXPECT_NE(broken.exit_code, 0) << broken.out;
  EXPECT_NE(broken.err.find("share/telearm/models/so101/so101_new_calib.urdf"), std::string::npos) << broken.err;
}

TEST_F(Installed, DoctorFindsEverythingUnderThePrefix) {
  const fs::path empty = root_ / "empty";
  fs::create_directories(empty);
  const auto r = run_command_env(env(), telearm() + " doctor --port " + std::to_string(free_tcp_port()) + " --sysfs-root " + empty.string() +
                                            " --dev-root " + empty.string());
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  const std::string share = fs::weakly_canonical(prefix() / "share/telearm").string();
  EXPECT_NE(r.out.find("ok    UI: " + share + "/web (installed)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ok    models: " + share + "/models (installed)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ok    firmware ELF: " + share + "/firmware/telearm_fw.elf (installed)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("ok    telearm-avrsim: " + (prefix() / "bin/telearm-avrsim").string() + " (installed) runs the firmware"), std::string::npos)
      << r.out;
  EXPECT_EQ(r.out.find(TELEARM_TEST_BUILD_DIR), std::string::npos) << "the installed telearm used the build tree:\n" << r.out;
  EXPECT_NE(r.out.find("(installed layout)"), std::string::npos) << r.out;
}

// telearm run --robot sim from `bin`: its link must answer with the UI under `share`, which gets
// a mark only that copy has (so the page cannot be the build tree's).
void expect_run_serves_its_own_ui(const fs::path& bin, const fs::path& share, const fs::path& scratch, const std::string& env) {
  const fs::path index = share / "web/index.html";
  const std::string original = slurp(index);
  const std::string mark = "<!-- installed copy " + std::to_string(::getpid()) + " -->";
  write_file(index, original + mark);
  Background run("env " + env + (bin / "telearm").string() + " run --robot sim --port 0 --calibration builtin --db " + (scratch / "rec.sqlite").string(),
                 (scratch / "run-stderr.txt").string());
  const std::string link = run.read_line(60s);
  ASSERT_EQ(link.rfind("http://127.0.0.1:", 0), 0u) << "no link; stderr: " << slurp(scratch / "run-stderr.txt");
  const auto colon = link.rfind(':');
  const auto slash = link.find('/', colon);
  const auto port = static_cast<unsigned short>(std::stoi(link.substr(colon + 1, slash - colon - 1)));
  HttpReply page;
  // The link is printed once the server listens; retried only while nothing answers at all.
  for (auto end = std::chrono::steady_clock::now() + 30s; std::chrono::steady_clock::now() < end && page.status == 0;)
    page = http_get(port, link.substr(slash), 5s);
  EXPECT_EQ(page.status, 200);
  EXPECT_NE(page.body.find(mark), std::string::npos) << page.body.substr(0, 300);
  const std::string about = run.read_line(10s);
  EXPECT_NE(about.find("UI " + fs::weakly_canonical(share / "web").string()), std::string::npos) << about;
  EXPECT_EQ(run.stop(), 0);
  write_file(index, original);
}

TEST_F(Installed, RunServesTheInstalledUi) {
  expect_run_serves_its_own_ui(prefix() / "bin", prefix() / "share/telearm", root_, env());
}

#ifdef TELEARM_TEST_CPACK
// The .deb: built by CPack from this build tree, its control fields, and its contents run.
TEST_F(Installed, TheDebHasItsFieldsAndRunsFromWhereItUnpacks) {
  const fs::path out = root_ / "deb";
  const auto t0 = std::chrono::steady_clock::now();
  const auto pack = run_command_env("", std::string(TELEARM_TEST_CPACK) + " --config " + TELEARM_TEST_BUILD_DIR + "/CPackConfig.cmake -B " + out.string());
  const double pack_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(pack.exit_code, 0) << pack.out << pack.err;
  std::cout << "cpack: " << pack_s << " s\n";
  fs::path deb;
  for (const auto& e : fs::directory_iterator(out))
    if (e.path().extension() == ".deb") deb = e.path();
  ASSERT_FALSE(deb.empty()) << pack.out;
  const auto field = [&](const std::string& name) {
    const auto r = run_command_env("", "dpkg-deb -f " + deb.string() + " " + name);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return r.out.empty() ? r.out : r.out.substr(0, r.out.size() - 1);
  };
  EXPECT_EQ(field("Package"), "telearm");
  EXPECT_EQ(field("Version"), TELEARM_TEST_VERSION);
  const std::string arch = run_command_env("", "dpkg --print-architecture").out;
  EXPECT_EQ(field("Architecture") + "\n", arch);
  const std::string depends = field("Depends");
  // dpkg-shlibdeps: the run-time packages of what telearm and telearm-avrsim link.
  for (const char* pkg : {"libc6", "libstdc++6", "libsimavr", "libsqlite3-0", "libfmt"}) EXPECT_NE(depends.find(pkg), std::string::npos) << pkg << " in " << depends;
  EXPECT_EQ(field("Recommends"), "avrdude");  // deps/debian.txt: avrdude deb:Recommends
  EXPECT_EQ(field("Section"), "electronics");
  const auto list = run_command_env("", "dpkg-deb -c " + deb.string());
  for (const char* f : {"./usr/bin/telearm", "./usr/bin/telearm-avrsim", "./usr/lib/udev/rules.d/60-telearm.rules", "./usr/share/telearm/web/index.html",
                        "./usr/share/telearm/firmware/telearm_fw.hex"})
    EXPECT_NE(list.out.find(std::string(f) + "\n"), std::string::npos) << f;
  // Unpacked into a fresh root (as dpkg would place it), the CLI runs from there.
  const fs::path unpacked = root_ / "unpacked";
  ASSERT_EQ(run_command_env("", "dpkg-deb -x " + deb.string() + " " + unpacked.string()).exit_code, 0);
  const auto fk = run_command_env(env(), (unpacked / "usr/bin/telearm").string() + " fk --model so101 --deg 0 0 0 0 0 --json");
  EXPECT_EQ(fk.exit_code, 0) << fk.err;
  const auto doc = run_command_env(env(), (unpacked / "usr/bin/telearm").string() + " doctor --port " + std::to_string(free_tcp_port()) +
                                              " --dev-root " + unpacked.string() + " --sysfs-root " + unpacked.string());
  EXPECT_EQ(doc.exit_code, 0) << doc.out;
  EXPECT_NE(doc.out.find("ok    firmware ELF: " + fs::weakly_canonical(unpacked / "usr/share/telearm/firmware/telearm_fw.elf").string() + " (installed)"),
            std::string::npos)
      << doc.out;
  expect_run_serves_its_own_ui(unpacked / "usr/bin", unpacked / "usr/share/telearm", root_, env());

  // As a Debian user installs it: apt-get install ./telearm.deb in a clean Debian 12 root (apt
  // brings the declared dependencies from the mirror, nothing else), then the installed station
  // on sim and on avrsim and the installed fk (scripts/deb-check). It needs root, debootstrap
  // and the Debian mirror; where one is missing it says so and checks the rest only.
  const bool root = ::geteuid() == 0;
  const bool debootstrap = run_command_env("", "command -v debootstrap").exit_code == 0;
  const bool mirror = run_command_env("", "curl -sfI --max-time 15 http://deb.debian.org/debian/dists/bookworm/Release").exit_code == 0;
  if (!(root && debootstrap && mirror)) {
    std::cout << "deb-check in a clean root: not run (" << (!root ? "not root" : !debootstrap ? "no debootstrap" : "the Debian mirror does not answer")
              << "); run scripts/deb-check " << deb.string() << " where it can\n";
    return;
  }
  const auto t1 = std::chrono::steady_clock::now();
  const auto check = run_command_env("", std::string(TELEARM_TEST_SOURCE_DIR) + "/scripts/deb-check " + deb.string());
  const double check_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
  EXPECT_NE(check.out.find("passed"), std::string::npos) << check.out << check.err;
  std::cout << "deb-check in a clean Debian 12 root: " << check_s << " s\n" << check.out;
}
#endif

}  // namespace
}  // namespace telearm::testing
