// eeprom_image.cpp — raw EEPROM image load/save (see the header).
#include "eeprom_image.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace telearm::avrsim {

bool load_eeprom_image(const std::string& path, std::span<std::uint8_t> eeprom) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return false;
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read EEPROM image '" + path + "': " + std::strerror(errno));
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.size() != eeprom.size()) {
    throw std::runtime_error("EEPROM image '" + path + "' has " + std::to_string(bytes.size()) +
                             " bytes, expected " + std::to_string(eeprom.size()) +
                             " (the MCU's EEPROM size); delete it to start from an erased EEPROM");
  }
  std::memcpy(eeprom.data(), bytes.data(), eeprom.size());
  return true;
}

void save_eeprom_image(const std::string& path, std::span<const std::uint8_t> eeprom) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(eeprom.data()), static_cast<std::streamsize>(eeprom.size()));
    if (!out) throw std::runtime_error("cannot write EEPROM image '" + tmp + "': " + std::strerror(errno));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw std::runtime_error("cannot replace EEPROM image '" + path + "': " + std::strerror(errno));
}

}  // namespace telearm::avrsim
