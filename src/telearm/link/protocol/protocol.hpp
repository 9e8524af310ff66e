// Umbrella include for the protocol v1 codec: constants, CRC, frame writer/reader, byte-fed
// parser and typed messages. Host and firmware include this one header.
#ifndef TELEARM_LINK_PROTOCOL_PROTOCOL_HPP
#define TELEARM_LINK_PROTOCOL_PROTOCOL_HPP

#include "telearm/link/protocol/crc32c.hpp"
#include "telearm/link/protocol/frame.hpp"
#include "telearm/link/protocol/frame_parser.hpp"
#include "telearm/link/protocol/messages.hpp"
#include "telearm/link/protocol/protocol_names.hpp"
#include "telearm/link/protocol/protocol_v1.hpp"

#endif
