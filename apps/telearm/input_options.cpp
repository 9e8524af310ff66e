// `telearm run|script --leader ... --imu ...`: the input devices behind the station's input
// sources (src/telearm/input, docs/input.md). Each is added to the station before it starts; a
// device that cannot be opened stops the start with its own message.
#include "commands.hpp"

#include "telearm/input/bus_leader.hpp"
#include "telearm/input/pot_leader.hpp"
#include "telearm/input/serial_imu.hpp"
#include "telearm/station/station.hpp"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <sstream>
#include <stdexcept>

namespace telearm::cli {
namespace {

/// `--leader avrsim`: our leader firmware in simavr (telearm-avrsim with an --adc-pty), for trying
/// the leader without one and for tests: its pots are moved by "adc CH MILLIVOLTS" lines on the
/// pty it prints.
class SimulatedPotLeader final : public input::InputDevice {
 public:
  explicit SimulatedPotLeader(input::PotLeaderCalibration cal) : cal_(std::move(cal)) {}
  std::string describe() const override {
    return dev_ ? fmt::format("{} (simulated in telearm-avrsim; pots: 'adc CH MILLIVOLTS' lines on {})", dev_->describe(), sim_->adc_pty())
                : "simulated potentiometer leader (telearm-avrsim)";
  }
  void start(input::Sink& sink) override {
    sim_ = std::make_unique<input::PotLeaderSim>(cal_);
    dev_ = sim_->make_device();
    dev_->start(sink);
    std::fprintf(stderr, "telearm: simulated leader arm: set its pots with lines 'adc CH MILLIVOLTS' on %s\n", sim_->adc_pty().c_str());
  }
  void stop() noexcept override {
    if (dev_) dev_->stop();
    sim_.reset();
  }
  input::DeviceStats stats() const override { return dev_ ? dev_->stats() : input::DeviceStats{}; }

 private:
  input::PotLeaderCalibration cal_;
  std::unique_ptr<input::PotLeaderSim> sim_;
  std::unique_ptr<input::PotLeader> dev_;
};

std::vector<std::uint8_t> parse_ids(const std::string& text) {
  std::vector<std::uint8_t> ids;
  std::stringstream in(text);
  for (std::string item; std::getline(in, item, ',');) {
    std::size_t used = 0;
    int v = -1;
    try {
      v = std::stoi(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != item.size() || v < 0 || v > 252)
      throw std::invalid_argument(fmt::format("--leader-ids: expected servo ids 0..252 separated by commas, got '{}'", text));
    ids.push_back(static_cast<std::uint8_t>(v));
  }
  return ids;
}

std::string after_colon(const std::string& spec, std::string_view option) {
  const std::string dev = spec.substr(spec.find(':') + 1);
  if (dev.empty()) throw std::invalid_argument(fmt::format("{} {}: expected a device after the colon, e.g. /dev/ttyUSB0", option, spec));
  return dev;
}

// --imu-frame auto|zup|ned and --imu-heading engage|DEG.
input::OrientationFrame imu_frame(const std::string& frame, const std::string& heading) {
  input::FramePreset preset = input::FramePreset::zup;
  if (frame == "ned") preset = input::FramePreset::ned;
  else if (!frame.empty() && frame != "zup" && frame != "auto")
    throw std::invalid_argument(fmt::format("--imu-frame: expected auto, zup or ned, got '{}'", frame));
  input::OrientationFrame f = input::OrientationFrame::for_preset(preset);
  // auto (the default): ned for the MinIMU-9 firmware's "!ANG:" lines, zup for quaternion lines.
  f.preset_from_device = frame.empty() || frame == "auto";
  if (!heading.empty() && heading != "engage") {
    std::size_t used = 0;
    double deg = NAN;
    try {
      deg = std::stod(heading, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != heading.size() || !(deg >= -360 && deg <= 360))
      throw std::invalid_argument(fmt::format("--imu-heading: expected engage or degrees -360..360, got '{}'", heading));
    f.heading_at_engage = false;
    f.heading_rad = deg * M_PI / 180;
  }
  return f;
}

}  // namespace

void add_input_options(CLI::App* cmd, StationCliOptions& o) {
  cmd->add_option("--leader", o.leader,
                  "A leader arm as an input source (docs/input.md): avrsim (our leader firmware in simavr), serial:DEV (a "
                  "potentiometer leader on our leader firmware), feetech:DEV or dynamixel:DEV (an unpowered bus-servo arm, e.g. an SO-101)");
  cmd->add_option("--leader-calibration", o.leader_calibration,
                  "The leader's calibration: for avrsim/serial a potentiometer file (docs/input-pot-leader.md), for feetech/dynamixel "
                  "a LeRobot leader calibration (docs/input-bus.md); default: centred pots / tick 2048 = 0 rad");
  cmd->add_option("--leader-ids", o.leader_ids, "feetech/dynamixel leader: servo ids, joints first and the gripper last (default 1..dof+1)");
  cmd->add_option("--leader-baud", o.leader_baud, "The leader's baud rate (default 115200 for our firmware, 1000000 for bus servos)");
  cmd->add_option("--imu", o.imu,
                  "A serial IMU as an input source: serial:DEV[@BAUD] sending MinIMU-9 AHRS '!ANG:' lines or 'Q w x y z' lines "
                  "(docs/input-imu.md)");
  cmd->add_option("--imu-frame", o.imu_frame,
                  "The IMU's reference frame: auto (default: ned for the MinIMU-9 AHRS firmware's '!ANG:' lines, north-east-down; "
                  "zup for quaternion lines), zup (a sender in a z-up frame) or ned");
  cmd->add_option("--imu-heading", o.imu_heading,
                  "engage (default: the IMU's forward when the clutch engages is the robot's +x) or DEG: the yaw the IMU reports when "
                  "pointed along the robot's +x");
}

template <class F>
auto calibration_from(const std::string& path, F&& load) {
  try {
    return load(path);
  } catch (const std::exception& e) {
    throw std::invalid_argument(fmt::format("--leader-calibration: {}", e.what()));
  }
}

void add_input_devices(station::Station& st, const StationCliOptions& o) {
  using telearm::station::InputSource;
  if (!o.leader.empty()) {
    const std::string& spec = o.leader;
    if (spec == "avrsim" || spec.rfind("serial:", 0) == 0) {
      input::PotLeaderCalibration cal =
          o.leader_calibration.empty() ? input::default_pot_leader_calibration()
                                       : calibration_from(o.leader_calibration, [](const std::string& p) { return input::load_pot_leader_calibration(p); });
      if (spec == "avrsim") {
        st.add_input_device(InputSource::leader, std::make_unique<SimulatedPotLeader>(std::move(cal)));
      } else {
        input::PotLeaderOptions po;
        if (o.leader_baud) po.baud = o.leader_baud;
        const std::string dev = after_colon(spec, "--leader");
        st.add_input_device(InputSource::leader, std::make_unique<input::PotLeader>(link::serial_factory(dev, po.baud), dev, std::move(cal), po));
      }
    } else if (spec.rfind("feetech:", 0) == 0 || spec.rfind("dynamixel:", 0) == 0) {
      input::BusLeaderOptions bo;
      bo.protocol = spec.rfind("feetech:", 0) == 0 ? bus::Protocol::feetech : bus::Protocol::dynamixel;
      if (o.leader_baud) bo.baud = o.leader_baud;
      bo.joints = st.dof();
      bo.has_gripper = true;
      bo.ids.clear();
      if (o.leader_ids.empty())
        for (int i = 1; i <= st.dof() + 1; ++i) bo.ids.push_back(static_cast<std::uint8_t>(i));
      else
        bo.ids = parse_ids(o.leader_ids);
      if (static_cast<int>(bo.ids.size()) == st.dof()) bo.has_gripper = false;  // joints only
      if (!o.leader_calibration.empty())
        bo.calibration = calibration_from(o.leader_calibration, [](const std::string& p) { return input::load_leader_calibration(p); });
      input::validate(bo);
      st.add_input_device(InputSource::leader, input::make_bus_leader(after_colon(spec, "--leader"), std::move(bo)));
    } else {
      throw std::invalid_argument(fmt::format("--leader: expected avrsim, serial:DEV, feetech:DEV or dynamixel:DEV, got '{}'", spec));
    }
  } else if (!o.leader_calibration.empty() || !o.leader_ids.empty() || o.leader_baud) {
    throw std::invalid_argument("--leader-calibration, --leader-ids and --leader-baud need --leader");
  }
  if (!o.imu.empty()) {
    if (o.imu.rfind("serial:", 0) != 0) throw std::invalid_argument(fmt::format("--imu: expected serial:DEV[@BAUD], got '{}'", o.imu));
    std::string dev = after_colon(o.imu, "--imu");
    int baud = static_cast<int>(input::kDefaultImuBaud);
    if (const auto at = dev.find('@'); at != std::string::npos) {
      const std::string b = dev.substr(at + 1);
      std::size_t used = 0;
      try {
        baud = std::stoi(b, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (b.empty() || used != b.size() || baud <= 0) throw std::invalid_argument(fmt::format("--imu {}: expected a baud rate after '@', got '{}'", o.imu, b));
      dev.resize(at);
    }
    st.add_input_device(InputSource::imu, input::make_serial_imu(dev, baud));
    st.set_input_frame(InputSource::imu, imu_frame(o.imu_frame, o.imu_heading));
  } else if (!o.imu_frame.empty() || !o.imu_heading.empty()) {
    throw std::invalid_argument("--imu-frame and --imu-heading need --imu");
  }
}

}  // namespace telearm::cli
