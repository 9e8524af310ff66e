// `telearm run` (the station with its browser UI), `telearm script` (operator messages as JSON
// lines, docs/api.md) and `telearm replay ID` (drive an arm along a recorded session). All three
// build the same Station from the same options: model, calibration, scene, robot backend.
#include "commands.hpp"

#include "telearm/model/model_file.hpp"
#include "telearm/model/urdf_import.hpp"
#include "telearm/server/tls.hpp"
#ifdef TELEARM_HAVE_CAMERA
#include "telearm/camera/camera_source.hpp"
#endif
#include "telearm/server/web_server.hpp"
#include "telearm/station/lerobot_calibration.hpp"
#include "telearm/station/robot_backend.hpp"
#include "telearm/station/script_runner.hpp"
#include "telearm/station/station.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <arpa/inet.h>
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <type_traits>
#include <vector>

namespace telearm::cli {

namespace {

std::string self_path() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  return n > 0 ? std::string(buf, static_cast<std::size_t>(n)) : std::string();
}

}  // namespace

namespace {

// A telearm calibration file, or a LeRobot one (detected by its shape: lerobot_calibration.hpp),
// imported onto the model with the same mapping as `calibrate --import-lerobot`.
Calibration load_calibration_file(const std::string& path, const RobotModel& model, bool& lerobot) {
  lerobot = false;
  if (path.empty() || path == "builtin") return Calibration::default_for(model);
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("--calibration: cannot open '{}'", path));
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw std::invalid_argument(fmt::format("--calibration: '{}' is not valid JSON: {}", path, e.what()));
  }
  if (is_lerobot_calibration(doc)) {
    lerobot = true;
    LerobotImport imported = import_lerobot_calibration(doc, model, path);
    for (const std::string& note : imported.notes) std::fprintf(stderr, "telearm: %s\n", note.c_str());
    return std::move(imported.calibration);
  }
  Calibration cal = Calibration::from_json(doc, path);
  cal.validate(model);
  return cal;
}

}  // namespace

Calibration load_calibration(const std::string& path, const RobotModel& model) {
  bool lerobot = false;
  return load_calibration_file(path, model, lerobot);
}

std::string default_robot(const StationCliOptions& o) {
  if (!o.robot.empty()) return o.robot;
  return o.model == "so101" ? "bussim" : "avrsim";
}

void add_station_options(CLI::App* cmd, StationCliOptions& o) {
  cmd->add_option("--robot", o.robot,
                  "sim | avrsim | serial:DEV | legacy:DEV | feetech:DEV | dynamixel:DEV (bus servos, e.g. feetech:/dev/ttyUSB0) | "
                  "bussim | bussim:dynamixel (bus servos emulated by telearm-bussim). Default: avrsim, or bussim for --model so101");
  cmd->add_option("--model", o.model, kModelHelp)->capture_default_str();
  cmd->add_option("--base", o.base_link, kBaseHelp);
  cmd->add_option("--tip", o.tip_link, kTipHelp);
  cmd->add_option("--calibration", o.calibration,
                  o.use_saved_calibration
                      ? "Calibration file (default: the one saved by calibration_save for this model if there is one, else built in; 'builtin': the built-in one)"
                      : "Calibration file (default or 'builtin': the thesis arm's, from its vertical pose; other arms: joint i on servo channel i, q = 0 at 90 deg)");
  cmd->add_option("--calibration-out", o.calibration_out,
                  "Where calibration_save writes (default: the --calibration file, or for run and calibrate the saved one for this model)");
  cmd->add_option("--scene", o.scene, "Scene document to load (docs/api.md)");
  cmd->add_option("--db", o.db, "Recording database (SQLite)")->capture_default_str();
  cmd->add_option("--rate-hz", o.rate_hz, "Control rate, 1..1000 Hz")->capture_default_str();
  cmd->add_flag("--no-collision", o.no_collision,
                "Run without the collision geometry: no clearance guard and no planning (the keep-out capsule checks stay)");
  cmd->add_option("--avrsim-log", o.avrsim_log, "avrsim: append the simulator's JSON lines (measured pulses) to this file");
  cmd->add_option("--avrsim-report-hz", o.avrsim_report_hz, "avrsim: measured-pulse lines per second in that log")->capture_default_str();
  cmd->add_option("--bus-baud", o.bus_baud, "feetech:/dynamixel: the bus's baud rate")->capture_default_str();
  cmd->add_option("--bus-model", o.bus_model, "Bus servo model: sts3215 (feetech default), xl330, xl430 (dynamixel default), xm430");
  cmd->add_option("--bus-ids", o.bus_ids, "Bus servo ids by channel, comma-separated (default: 1..N for the calibration's N channels)");
  cmd->add_option("--bus-centers", o.bus_centers, "Bus servos: per channel the tick at servo 90 deg, comma-separated (default 2048 each)");
  cmd->add_option("--bus-dirs", o.bus_dirs, "Bus servos: per channel 1, or -1 for a servo whose ticks fall as its angle grows");
  cmd->add_option("--bussim-args", o.bussim_args, "bussim: more telearm-bussim options, e.g. \"--drop 0.05 --seed 3\" (fault injection)");
  add_input_options(cmd, o);
}

namespace {

// "1,2,3" -> {1, 2, 3}; `what` names the option in the message.
template <class T>
std::vector<T> parse_list(const std::string& text, const char* what, double lo, double hi) {
  std::vector<T> out;
  if (text.empty()) return out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    std::size_t used = 0;
    double v = 0;
    try {
      v = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != item.size() || !(v >= lo && v <= hi) || (std::is_integral_v<T> && v != std::floor(v)))
      throw std::invalid_argument(fmt::format("{}: '{}' in '{}' (expected {} from {} to {}, comma-separated)", what, item, text,
                                              std::is_integral_v<T> ? "integers" : "numbers", lo, hi));
    out.push_back(static_cast<T>(v));
  }
  return out;
}

}  // namespace


std::unique_ptr<station::Station> make_station(const StationCliOptions& o) {
  RobotModel model = load_model(o.model, {o.base_link, o.tip_link});
  // run / calibrate keep the operator's saved calibration (like the recordings) and start from it;
  // script and replay stay deterministic: only what the command line names.
  const std::string saved = o.use_saved_calibration ? default_calibration_path(model.name()) : std::string();
  std::string cal_file = o.calibration;
  if (cal_file.empty() && !saved.empty() && std::filesystem::exists(saved)) {
    cal_file = saved;
    std::fprintf(stderr, "telearm: calibration from %s (saved earlier; --calibration builtin ignores it)\n", saved.c_str());
  }
  bool lerobot = false;
  Calibration cal = load_calibration_file(cal_file, model, lerobot);
  station::Scene scene;
  if (!o.scene.empty()) scene = station::Scene::load(o.scene);
  station::BackendOptions bo;
  bo.self_exe = self_path();
  bo.avrsim_log_path = o.avrsim_log;
  bo.avrsim_report_hz = o.avrsim_report_hz;
  // Bus servos: the calibration's channels are the servos (ids 1..N unless given), and its pulse
  // range is what the backend's µs mean (robot_backend.hpp).
  bo.bus_baud = o.bus_baud;
  bo.bus_model = o.bus_model;
  // The calibration's bus fields (ids, centre ticks, directions, ranges) when it has them;
  // --bus-ids / --bus-centers / --bus-dirs override them channel by channel.
  bus_map_into(cal, bo);
  auto override_with = [](auto& from_calibration, const auto& given) {
    if (from_calibration.size() < given.size()) from_calibration.resize(given.size());
    std::copy(given.begin(), given.end(), from_calibration.begin());
  };
  std::vector<std::uint8_t> ids_given;
  for (int id : parse_list<int>(o.bus_ids, "--bus-ids", 0, 253)) ids_given.push_back(static_cast<std::uint8_t>(id));
  const std::vector<int> dirs_given = parse_list<int>(o.bus_dirs, "--bus-dirs", -1, 1);
  for (int d : dirs_given)
    if (d == 0) throw std::invalid_argument(fmt::format("--bus-dirs: '{}' (expected 1 or -1 per channel)", o.bus_dirs));
  override_with(bo.bus_ids, ids_given);
  override_with(bo.bus_center_ticks, parse_list<double>(o.bus_centers, "--bus-centers", -1e6, 1e6));
  override_with(bo.bus_dirs, dirs_given);
  bo.pulse_min_us = cal.pulse_min_us;
  bo.pulse_max_us = cal.pulse_max_us;
  {
    std::istringstream args(o.bussim_args);
    for (std::string a; args >> a;) bo.bussim_args.push_back(a);
  }
  station::StationOptions so;
  so.rate_hz = o.rate_hz;
  so.collision = !o.no_collision;
  // Collision meshes resolve as the page's visual meshes do: against the URDF's directory.
  if (const std::string urdf = model_urdf_path(o.model); !urdf.empty()) so.mesh_dir = std::filesystem::absolute(urdf).parent_path().string();
  const std::string robot = default_robot(o);
  so.robot = robot;
  // The jaw's travel from its bus range (LeRobot's 0..100 %), when the calibration has one.
  if (const auto grip = cal.gripper_servo_deg()) std::tie(so.gripper_closed_servo_deg, so.gripper_open_servo_deg) = *grip;
  // calibration_save writes telearm's format: never over a LeRobot file.
  so.calibration_path = !o.calibration_out.empty()                                       ? o.calibration_out
                        : !o.calibration.empty() && o.calibration != "builtin" && !lerobot ? o.calibration
                                                                                          : saved;
  if (!o.db.empty()) {
    const std::filesystem::path parent = std::filesystem::path(o.db).parent_path();
    if (!parent.empty()) std::filesystem::create_directories(parent);
    so.recording_db = o.db;
  }
  auto st = std::make_unique<station::Station>(std::move(model), std::move(cal), station::make_backend(robot, bo), so, std::move(scene));
  add_input_devices(*st, o);
  return st;
}

namespace {

// The built UI: --web-dir, else $TELEARM_WEB_DIR (an installed telearm sets it to
// PREFIX/share/telearm/web: resources.hpp), else the source tree's web/dist.
std::string web_dir(const std::string& given) {
  if (!given.empty()) return given;
  if (const char* env = std::getenv("TELEARM_WEB_DIR"); env && *env) return env;
#ifdef TELEARM_WEB_DIR_DEFAULT
  if (std::filesystem::exists(std::string(TELEARM_WEB_DIR_DEFAULT) + "/index.html")) return TELEARM_WEB_DIR_DEFAULT;
#endif
  return "";
}

#ifdef TELEARM_HAVE_CAMERA
// The capture library's latest-frame slot as the server's camera feed (server/camera_feed.hpp).
class CameraSourceFeed : public server::CameraFeed {
 public:
  explicit CameraSourceFeed(camera::CameraSource& src) : src_(src) {}
  server::CameraFeedFrame latest() override {
    server::CameraFeedFrame f;
    auto frame = src_.latest();
    if (!frame) return f;
    f.seq = frame->seq;
    f.capture_unix_us = frame->capture_unix_us;
    f.captured = frame->captured;
    f.width = frame->width;
    f.height = frame->height;
    f.jpeg = std::shared_ptr<const std::string>(frame, &frame->jpeg);  // shares the frame's lifetime
    return f;
  }
  server::CameraFeedStatus status() override {
    const camera::CameraStats st = src_.stats();
    server::CameraFeedStatus s;
    s.state = camera::to_string(st.state);
    s.error = st.last_error;
    s.source = st.source;
    s.max_fps = src_.options().max_fps;
    s.max_width = src_.options().max_width;
    s.max_height = src_.options().max_height;
    return s;
  }

 private:
  camera::CameraSource& src_;
};
#endif

// 127.0.0.0/8, ::1 and "localhost": only this machine can connect.
bool listen_is_loopback(const std::string& listen) {
  if (listen == "localhost") return true;
  unsigned char a[16];
  if (inet_pton(AF_INET, listen.c_str(), a) == 1) return a[0] == 127;
  if (inet_pton(AF_INET6, listen.c_str(), a) != 1) return false;
  static constexpr unsigned char kLoopback6[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
  static constexpr unsigned char kMapped4[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff};
  return std::memcmp(a, kLoopback6, 16) == 0 || (std::memcmp(a, kMapped4, 12) == 0 && a[12] == 127);
}

// The names a self-signed certificate is made for: the listen address (when it names one) and
// this machine's host name, besides localhost and the loopback addresses (tls.hpp).
std::vector<std::string> certificate_names(const std::string& listen) {
  std::vector<std::string> names{listen};
  char host[256] = {};
  if (gethostname(host, sizeof host - 1) == 0 && host[0]) {
    names.emplace_back(host);
    if (std::strchr(host, '.') == nullptr) names.emplace_back(std::string(host) + ".local");
  }
  return names;
}

}  // namespace

void add_station_commands(CLI::App& app) {
  // run ---------------------------------------------------------------------------------------
  struct RunCli {
    StationCliOptions station;
    std::string listen = "127.0.0.1", token, web;
    unsigned short port = 8080;
    double telemetry_hz = 50;
    bool tls = false, insecure_http = false;
    std::string cert, key, tls_dir;
    std::string camera;
    double camera_fps = 15;
  };
  auto rc = std::make_shared<RunCli>();
  rc->station.db = default_recording_path();
  rc->station.use_saved_calibration = true;
  CLI::App* run = app.add_subcommand("run", "Start the station and its browser UI (default: the real firmware in simavr); prints the link to open");
  add_station_options(run, rc->station);
  run->add_option("--listen", rc->listen, "Address to bind (loopback by default: other machines need an explicit address)")->capture_default_str();
  run->add_option("--port", rc->port, "TCP port (0: any free port)")->capture_default_str();
  run->add_option("--token", rc->token, "Access token (default: a fresh random one per start)");
  run->add_option("--web-dir", rc->web, "The built UI (default: the installed share/telearm/web, else web/dist of this source tree)");
  run->add_option("--telemetry-hz", rc->telemetry_hz, "State push rate to the browsers")->capture_default_str();
  run->add_flag("--tls", rc->tls,
                "Serve HTTPS and WSS (first use makes a self-signed certificate in the config folder; its SHA-256 "
                "fingerprint is printed beside the link)");
  run->add_option("--cert", rc->cert, "TLS certificate chain (PEM) to use instead of the self-signed one (with --key; implies --tls)");
  run->add_option("--key", rc->key, "Its private key (PEM, mode 0600)");
  run->add_option("--tls-dir", rc->tls_dir, "Where the self-signed pair is kept (default: $XDG_CONFIG_HOME/telearm/tls or ~/.config/telearm/tls)");
  run->add_option("--camera", rc->camera,
                  "Relay a camera to the page: /dev/videoN (V4L2, MJPEG or YUYV), an MJPEG-over-HTTP URL, or lavfi:GRAPH "
                  "(a test pattern, e.g. lavfi:testsrc2=size=640x480:rate=30)");
  run->add_option("--camera-fps", rc->camera_fps, "Camera frames per second at most (1..30)")->capture_default_str();
  run->add_flag("--insecure-http", rc->insecure_http,
                "Allow plain HTTP on a non-loopback address (the token and every command travel in clear text)");
  run->callback([rc] {
    if (rc->cert.empty() != rc->key.empty()) throw std::invalid_argument("--cert and --key: give both (a certificate and its private key) or neither");
    if (!rc->cert.empty()) rc->tls = true;
    if (rc->tls && rc->insecure_http) throw std::invalid_argument("--insecure-http: not with --tls (TLS is not plain HTTP)");
    if (!rc->tls && !rc->insecure_http && !listen_is_loopback(rc->listen))
      throw std::invalid_argument(fmt::format(
          "--listen {}: not a loopback address, and plain HTTP would carry the access token and every command in clear "
          "text to anyone on the path (who could then drive the arm). Add --tls (HTTPS with a self-signed certificate, or "
          "--cert/--key), or --insecure-http if the network is yours alone.",
          rc->listen));
    if (!(rc->telemetry_hz >= 1 && rc->telemetry_hz <= 500))
      throw std::invalid_argument(fmt::format("--telemetry-hz: expected 1..500, got {}", rc->telemetry_hz));
    if (!rc->token.empty() && rc->token.size() < 8) throw std::invalid_argument("--token: expected at least 8 characters");
    // SIGINT / SIGTERM are taken by sigwait below: block them before any thread starts.
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
    std::signal(SIGPIPE, SIG_IGN);
    auto st = make_station(rc->station);
    st->start();
    server::ServerOptions so;
    so.listen = rc->listen;
    so.port = rc->port;
    so.token = rc->token;
    so.static_dir = web_dir(rc->web);
    so.telemetry_hz = rc->telemetry_hz;
    std::optional<server::TlsIdentity> tls_id;
    if (rc->tls) {
      tls_id = rc->cert.empty() ? server::ensure_self_signed(rc->tls_dir.empty() ? server::default_config_dir() + "/tls" : rc->tls_dir,
                                                             certificate_names(rc->listen))
                                : server::load_identity(rc->cert, rc->key);
      so.tls = true;
      so.tls_cert_file = tls_id->cert_file;
      so.tls_key_file = tls_id->key_file;
    }
    server::WebServer web(so, *st);
#ifdef TELEARM_HAVE_CAMERA
    std::unique_ptr<camera::CameraSource> cam;
    std::unique_ptr<CameraSourceFeed> cam_feed;
    if (!rc->camera.empty()) {
      if (!(rc->camera_fps >= 1 && rc->camera_fps <= 30)) throw std::invalid_argument(fmt::format("--camera-fps: expected 1..30, got {}", rc->camera_fps));
      camera::CameraOptions co;
      co.source = rc->camera;
      co.max_fps = rc->camera_fps;
      cam = std::make_unique<camera::CameraSource>(co);  // checks the source's form
      cam_feed = std::make_unique<CameraSourceFeed>(*cam);
      cam->on_frame([&web] { web.camera_frame_ready(); });
      web.set_camera(cam_feed.get());
    }
#else
    if (!rc->camera.empty())
      throw std::invalid_argument("--camera: this telearm was built without the camera (FFmpeg's libavformat, libavcodec, libavdevice, libswscale: "
                                  "install the packages in deps/debian-test.txt and build again)");
#endif
    // The welcome's mesh_url values are /meshes/<path relative to the URDF's directory>
    // (package://NAME/ maps to that directory too): serve that directory there (for a URDF
    // built-in such as so101, its directory under models/).
    if (const std::string urdf = model_urdf_path(rc->station.model); !urdf.empty()) {
      const std::filesystem::path dir = std::filesystem::absolute(urdf).parent_path();
      web.add_static_root("/meshes/", dir.string());
    }
    web.start();
#ifdef TELEARM_HAVE_CAMERA
    if (cam) cam->start();
#endif
    // The first line is the link alone (tools and tests read it); the rest is for people.
    std::printf("%s\n", web.url().c_str());
    if (tls_id)
      std::printf("telearm station: TLS certificate %s%s (%s), SHA-256 %s: check that the browser shows this fingerprint\n",
                  tls_id->cert_file.c_str(), tls_id->created ? ", made now" : "", tls_id->subject.c_str(), tls_id->fingerprint_sha256.c_str());
    else if (!listen_is_loopback(rc->listen))
      std::printf("telearm station: WARNING plain HTTP on %s (--insecure-http): the token and every command are readable on the network\n",
                  rc->listen.c_str());
    std::printf("telearm station: %s on %s; UI %s; Ctrl-C stops (the arm is disarmed first)\n", st->model().name().c_str(),
                st->backend().describe().c_str(), so.static_dir.empty() ? "NOT BUILT (npm run build in web/)" : so.static_dir.c_str());
    std::fflush(stdout);
    int sig = 0;
    sigwait(&stop_signals, &sig);
    std::printf("telearm station: stopping (%s)\n", sig == SIGINT ? "SIGINT" : "SIGTERM");
    std::fflush(stdout);
    web.stop();
#ifdef TELEARM_HAVE_CAMERA
    if (cam) cam->stop();
#endif
    st->stop();
  });

  // script ------------------------------------------------------------------------------------
  struct ScriptCli {
    StationCliOptions station;
    double state_hz = 20, linger_s = 0.2;
  };
  auto s = std::make_shared<ScriptCli>();
  s->station.robot = "sim";
  s->station.db = default_recording_path();
  CLI::App* script = app.add_subcommand("script", "Run operator messages from stdin (JSON lines, docs/api.md); states and replies to stdout");
  add_station_options(script, s->station);
  script->add_option("--state-hz", s->state_hz, "State lines per second (0: only the last)")->capture_default_str();
  script->add_option("--linger-s", s->linger_s, "Keep running this long after the last line")->capture_default_str();
  script->callback([s] {
    if (!(s->state_hz >= 0 && s->state_hz <= 1000)) throw std::invalid_argument(fmt::format("--state-hz: expected 0..1000, got {}", s->state_hz));
    if (!(s->linger_s >= 0 && s->linger_s <= 3600)) throw std::invalid_argument(fmt::format("--linger-s: expected 0..3600, got {}", s->linger_s));
    auto st = make_station(s->station);
    st->start();
    // Whatever ends the run, the station stops (and so disarms) before the process exits.
    auto fatal = [&](const char* what) {
      st->stop();
      std::fprintf(stderr, "telearm script: stopped (the arm was disarmed) after a fatal error: %s\n", what);
      throw CLI::RuntimeError(3);
    };
    station::ScriptSummary sum;
    try {
      station::ScriptRunner runner(*st, {s->state_hz, s->linger_s});
      sum = runner.run(std::cin, std::cout);
    } catch (const std::exception& e) {
      fatal(e.what());
    } catch (...) {
      fatal("an unknown exception");
    }
    // A read error on stdin looks like its end to the stream; stdio still knows.
    if (std::ferror(stdin)) fatal("reading stdin failed");
    st->stop();
    std::fprintf(stderr, "telearm script: %d lines, %d errors\n", sum.lines, sum.errors);
    if (sum.errors > 0) throw CLI::RuntimeError(1);
  });

  // replay ------------------------------------------------------------------------------------
  struct ReplayCli {
    StationCliOptions station;
    std::int64_t id = 0;
    double speed = 1;
    bool json = false;
  };
  auto r = std::make_shared<ReplayCli>();
  r->station.robot = "sim";
  r->station.db = default_recording_path();
  CLI::App* replay = app.add_subcommand("replay", "Drive the robot along a recorded session's commanded joints");
  replay->add_option("id", r->id, "Session id (telearm sessions)")->required();
  add_station_options(replay, r->station);
  replay->add_option("--speed", r->speed, "Time scale, 0.05..2")->capture_default_str();
  replay->add_flag("--json", r->json, "Print the final state as JSON");
  replay->callback([r] {
    if (!std::filesystem::exists(r->station.db)) throw std::invalid_argument(fmt::format("--db: no recording database at '{}'", r->station.db));
    auto st = make_station(r->station);
    st->start();
    auto check = [&](const nlohmann::json& reply) {
      if (!reply.value("ok", false)) {
        st->stop();
        throw std::invalid_argument(reply.value("error", std::string("refused")));
      }
    };
    // The recorder is not needed to replay; but the station opened it, which is harmless.
    check(st->handle({{"type", "arm"}}));
    st->wait_for([](const station::StationSnapshot& x) { return x.state == station::StationState::armed; }, std::chrono::seconds(2));
    check(st->handle({{"type", "replay"}, {"session", r->id}, {"speed", r->speed}}));
    st->wait_for([](const station::StationSnapshot& x) { return x.playback == station::PlaybackState::playing; }, std::chrono::seconds(2));
    const auto t0 = std::chrono::steady_clock::now();
    while (true) {
      const station::StationSnapshot x = st->snapshot();
      if (x.playback != station::PlaybackState::playing) break;
      if (x.state == station::StationState::estop || x.state == station::StationState::link_lost) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const station::StationSnapshot x = st->snapshot();
    const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (r->json) {
      nlohmann::json out = station::Station::state_to_json(x, st->model());
      out["replay"] = {{"id", r->id}, {"wall_s", took}};
      std::printf("%s\n", out.dump().c_str());
    } else {
      std::printf("replayed session %lld in %.2f s on %s; final state %s\n", static_cast<long long>(r->id), took, r->station.robot.c_str(),
                  station::to_string(x.state));
    }
    st->stop();
    if (x.state != station::StationState::hold && x.state != station::StationState::armed)
      throw std::runtime_error(fmt::format("replay ended in state {}", station::to_string(x.state)));
  });
}

}  // namespace telearm::cli
