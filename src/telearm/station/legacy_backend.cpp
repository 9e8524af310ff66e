// legacy_backend.cpp — `legacy:DEV` (placeholder until the thesis-protocol backend lands).
#include "telearm/station/robot_backend.hpp"

namespace telearm::station {

std::unique_ptr<RobotBackend> make_legacy_backend(const std::string& device) {
  throw BackendError("legacy:" + device + ": the thesis-protocol backend is not built yet");
}

}  // namespace telearm::station
