// eeprom_image.hpp — keeps the simulated EEPROM in a file across simulator runs.
//
// A real Arduino keeps its EEPROM (the telearm firmware stores its CONFIG there, with a CRC)
// through resets and power cycles; with --eeprom the simulated arm does too. The file is the raw
// image, exactly the MCU's EEPROM size (1024 bytes on the ATmega328P), as avrdude's
// "-U eeprom:r:file:r" would read it from a board.
#pragma once

#include <cstdint>
#include <span>
#include <string>

namespace telearm::avrsim {

// Copies the file into `eeprom` if the file exists (returns true); leaves `eeprom` untouched if
// it does not (returns false). Throws std::runtime_error on a size mismatch or read error.
bool load_eeprom_image(const std::string& path, std::span<std::uint8_t> eeprom);

// Writes `eeprom` to the file, replacing it atomically (temporary file + rename), so a crash
// mid-write leaves the previous image. Throws std::runtime_error on failure.
void save_eeprom_image(const std::string& path, std::span<const std::uint8_t> eeprom);

}  // namespace telearm::avrsim
