#include "robotkit/framing.h"

namespace robotkit {

uint16_t crc16(const uint8_t* data, size_t size, uint16_t crc) {
  for (size_t i = 0; i < size; ++i) {
    crc = static_cast<uint16_t>(crc ^ (static_cast<uint16_t>(data[i]) << 8));
    for (int bit = 0; bit < 8; ++bit) {
      crc = (crc & 0x8000u) ? static_cast<uint16_t>((crc << 1) ^ protocol::kCrcPoly)
                            : static_cast<uint16_t>(crc << 1);
    }
  }
  return static_cast<uint16_t>(crc ^ protocol::kCrcXorOut);
}

size_t cobs_encode(const uint8_t* data, size_t size, uint8_t* out, size_t capacity) {
  if (capacity < cobs_max_encoded(size)) return 0;
  size_t code_at = 0;  // where the current block's code byte goes
  size_t write = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < size; ++i) {
    if (data[i] == 0) {
      out[code_at] = code;
      code_at = write++;
      code = 1;
      continue;
    }
    out[write++] = data[i];
    if (++code == 0xFF) {
      out[code_at] = code;
      code_at = write++;
      code = 1;
    }
  }
  out[code_at] = code;
  return write;
}

bool cobs_decode(const uint8_t* frame, size_t size, uint8_t* out, size_t capacity,
                 size_t* decoded) {
  size_t read = 0;
  size_t write = 0;
  while (read < size) {
    const uint8_t code = frame[read];
    if (code == 0 || read + code > size) return false;
    for (size_t i = read + 1; i < read + code; ++i) {
      if (frame[i] == 0 || write >= capacity) return false;
      out[write++] = frame[i];
    }
    read += code;
    if (code != 0xFF && read < size) {
      if (write >= capacity) return false;
      out[write++] = 0;
    }
  }
  *decoded = write;
  return true;
}

size_t frame_packet(const uint8_t* packet, size_t size, uint8_t* out, size_t capacity) {
  if (capacity < 2) return 0;
  out[0] = 0x00;
  const size_t n = cobs_encode(packet, size, out + 1, capacity - 2);
  if (n == 0) return 0;
  out[n + 1] = 0x00;
  return n + 2;
}

bool FrameSplitter::feed(uint8_t byte) {
  if (complete_) {
    size_ = 0;
    complete_ = false;
  }
  if (byte == 0) {
    const bool frame = !overflowing_ && size_ > 0;
    overflowing_ = false;
    if (frame) {
      complete_ = true;
    } else {
      size_ = 0;
    }
    return frame;
  }
  if (overflowing_) return false;
  if (size_ >= sizeof buffer_) {
    overflowing_ = true;
    ++oversized_;
    size_ = 0;
    return false;
  }
  buffer_[size_++] = byte;
  return false;
}

}  // namespace robotkit
