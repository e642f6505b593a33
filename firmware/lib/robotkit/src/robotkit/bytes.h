// Explicit little-endian reads and writes (the wire's byte order), whatever the host's.
#pragma once

#include <cstdint>
#include <cstring>

namespace robotkit {

inline void put_u16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
inline void put_u32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline void put_u64(uint8_t* p, uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline void put_f32(uint8_t* p, float v) {
  static_assert(sizeof(float) == 4, "IEEE-754 single precision on the wire");
  uint32_t raw;
  std::memcpy(&raw, &v, sizeof raw);
  put_u32(p, raw);
}
inline uint16_t get_u16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
}
inline uint32_t get_u32(const uint8_t* p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline uint64_t get_u64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline float get_f32(const uint8_t* p) {
  const uint32_t raw = get_u32(p);
  float v;
  std::memcpy(&v, &raw, sizeof v);
  return v;
}

}  // namespace robotkit
