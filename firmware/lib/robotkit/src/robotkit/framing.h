// CRC-16/CCITT-FALSE and COBS framing (see docs/protocol.md, "Packet" and "Serial").
#pragma once

#include <cstddef>
#include <cstdint>

#include "robotkit/messages.h"

namespace robotkit {

// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor).
uint16_t crc16(const uint8_t* data, size_t size, uint16_t crc = protocol::kCrcInit);

// Bytes COBS may need for size input bytes (without the 0x00 delimiter).
constexpr size_t cobs_max_encoded(size_t size) { return size + size / 254 + 1; }

// COBS-encodes data into out (no zero byte in the result; the caller appends 0x00).
// Returns the encoded size, or 0 when out is too small.
size_t cobs_encode(const uint8_t* data, size_t size, uint8_t* out, size_t capacity);

// Inverts cobs_encode (frame without its delimiter). Returns false on a malformed frame
// (zero byte inside, block running past the end) or when out is too small.
bool cobs_decode(const uint8_t* frame, size_t size, uint8_t* out, size_t capacity,
                 size_t* decoded);

// A packet as it goes out on the serial line: 0x00, its COBS encoding, 0x00. The leading
// delimiter (allowed by the protocol) makes the host drop whatever console text preceded
// the first frame. Returns the bytes written, 0 when out is too small.
constexpr size_t kMaxSerialFrame = protocol::kMaxEncodedFrame + 1;
size_t frame_packet(const uint8_t* packet, size_t size, uint8_t* out, size_t capacity);

// Cuts a serial byte stream into frames at 0x00 delimiters. A frame that grows beyond
// kMaxEncodedFrame before its delimiter is dropped and counted; garbage costs at most the
// frame it lands in. Empty frames (0x00 0x00) are skipped.
class FrameSplitter {
 public:
  // Feeds one byte; true when it completed a frame (read it with frame()/size()).
  bool feed(uint8_t byte);
  // Drops a partial frame (the console consumed those bytes as a line).
  void reset() {
    size_ = 0;
    overflowing_ = false;
    complete_ = false;
  }
  const uint8_t* frame() const { return buffer_; }
  size_t size() const { return size_; }
  uint32_t oversized() const { return oversized_; }

 private:
  uint8_t buffer_[protocol::kMaxEncodedFrame] = {};
  size_t size_ = 0;
  bool overflowing_ = false;
  bool complete_ = false;
  uint32_t oversized_ = 0;
};

}  // namespace robotkit
