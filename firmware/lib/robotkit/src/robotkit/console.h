// The provisioning console over serial (hardware-free part): settings, line commands, and
// the demultiplexer that lets one USB serial port carry both console lines and COBS frames.
//
// Commands (one per line, replies are one line starting with "OK" or "ERR"):
//   help | version | show | set KEY VALUE | save | clear | reboot | link
//   KEY: wifi_ssid, wifi_password, broker (host[:port]), mqtt_user, mqtt_password, robot_id
// VALUE is the rest of the line (spaces allowed). Passwords are never echoed. `save` asks the
// glue to write the settings to NVS; nothing is ever compiled into the firmware.
#pragma once

#include <cstddef>
#include <cstdint>

#include "robotkit/framing.h"

namespace robotkit {

constexpr size_t kConsoleReplySize = 192;
constexpr size_t kConsoleLineSize = 160;

struct Settings {
  char wifi_ssid[33] = "";  // 802.11: at most 32 bytes
  char wifi_password[64] = "";  // WPA2: 8..63 characters, or empty for an open network
  char broker_host[64] = "";
  uint16_t broker_port = 1883;
  char mqtt_user[33] = "";
  char mqtt_password[65] = "";
  char robot_id[33] = "";  // [A-Za-z0-9_-]{1,32}: the MQTT topics' robotkit/<robot-id>/

  // WiFi and MQTT can start: an SSID, a broker and a robot id are set.
  bool complete() const;
};

enum class ConsoleAction : uint8_t {
  kNone,    // reply only
  kSave,    // write the settings to NVS
  kClear,   // erase the stored settings
  kReboot,  // restart the board
  kLink,    // switch the serial port to binary frames until reset
};

class Console {
 public:
  explicit Console(Settings& settings, const char* version = "robotkit-firmware")
      : settings_(settings), version_(version) {}
  // Handles one line (without its newline); writes a one-line reply (no newline).
  ConsoleAction handle_line(const char* line, char* reply, size_t capacity);

 private:
  ConsoleAction set(const char* key, const char* value, char* reply, size_t capacity);
  Settings& settings_;
  const char* version_;
};

// One serial port, two kinds of traffic: until the first packet frame arrives, printable
// lines ending in \n or \r are console commands; bytes ending in 0x00 are COBS frames. A
// packet frame starts with a COBS code byte below 0x20 (the header's reserved u16 is zero),
// so it is never taken for a line. A host that speaks the protocol sends 0x00 first, so
// half-typed console input never spoils its first frame.
class SerialDemux {
 public:
  enum class Event : uint8_t { kNone, kLine, kFrame };
  Event feed(uint8_t byte);
  const char* line() const { return line_; }
  const uint8_t* frame() const { return splitter_.frame(); }
  size_t frame_size() const { return splitter_.size(); }
  // The glue calls this once a frame decoded as a packet: from then on only frames count.
  void enter_link_mode() { link_mode_ = true; }
  bool link_mode() const { return link_mode_; }
  uint32_t oversized_frames() const { return splitter_.oversized(); }

 private:
  FrameSplitter splitter_;
  char line_[kConsoleLineSize] = {};
  size_t line_size_ = 0;
  bool line_ok_ = true;  // printable so far and not too long
  bool link_mode_ = false;
};

}  // namespace robotkit
