#include "robotkit/console.h"

#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace robotkit {

namespace {

bool copy_text(char* out, size_t capacity, const char* value) {
  const size_t n = std::strlen(value);
  if (n >= capacity) return false;
  std::memcpy(out, value, n + 1);
  return true;
}

bool valid_robot_id(const char* id) {
  const size_t n = std::strlen(id);
  if (n == 0 || n > 32) return false;
  for (size_t i = 0; i < n; ++i) {
    const char c = id[i];
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '-' || c == '_';
    if (!ok) return false;
  }
  return true;
}

// host[:port] with a host of [A-Za-z0-9.-] (a name or an IPv4 address).
bool parse_broker(const char* value, char* host, size_t capacity, uint16_t* port) {
  const char* colon = std::strchr(value, ':');
  const size_t n = colon ? static_cast<size_t>(colon - value) : std::strlen(value);
  if (n == 0 || n >= capacity) return false;
  for (size_t i = 0; i < n; ++i) {
    const char c = value[i];
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '-' || c == '.';
    if (!ok) return false;
  }
  uint16_t parsed = 1883;
  if (colon) {
    char* end = nullptr;
    const long p = std::strtol(colon + 1, &end, 10);
    if (end == colon + 1 || *end != '\0' || p < 1 || p > 65535) return false;
    parsed = static_cast<uint16_t>(p);
  }
  std::memcpy(host, value, n);
  host[n] = '\0';
  *port = parsed;
  return true;
}

}  // namespace

bool Settings::complete() const {
  return wifi_ssid[0] != '\0' && broker_host[0] != '\0' && robot_id[0] != '\0';
}

ConsoleAction Console::set(const char* key, const char* value, char* reply, size_t capacity) {
  bool ok = false;
  const char* problem = "value too long";
  if (std::strcmp(key, "wifi_ssid") == 0) {
    ok = value[0] != '\0' && copy_text(settings_.wifi_ssid, sizeof settings_.wifi_ssid, value);
    if (value[0] == '\0') problem = "empty SSID";
  } else if (std::strcmp(key, "wifi_password") == 0) {
    const size_t n = std::strlen(value);
    ok = (n == 0 || n >= 8) &&
         copy_text(settings_.wifi_password, sizeof settings_.wifi_password, value);
    problem = "WPA2 passwords have 8 to 63 characters";
  } else if (std::strcmp(key, "broker") == 0) {
    ok = parse_broker(value, settings_.broker_host, sizeof settings_.broker_host,
                      &settings_.broker_port);
    problem = "broker must be host[:port]";
  } else if (std::strcmp(key, "mqtt_user") == 0) {
    ok = copy_text(settings_.mqtt_user, sizeof settings_.mqtt_user, value);
  } else if (std::strcmp(key, "mqtt_password") == 0) {
    ok = copy_text(settings_.mqtt_password, sizeof settings_.mqtt_password, value);
  } else if (std::strcmp(key, "robot_id") == 0) {
    ok = valid_robot_id(value) && copy_text(settings_.robot_id, sizeof settings_.robot_id, value);
    problem = "robot_id is 1 to 32 of A-Z a-z 0-9 - _";
  } else {
    std::snprintf(reply, capacity, "ERR unknown key '%.32s'", key);
    return ConsoleAction::kNone;
  }
  if (ok) {
    std::snprintf(reply, capacity, "OK %s set (not saved yet: send save)", key);
  } else {
    std::snprintf(reply, capacity, "ERR %s: %s", key, problem);
  }
  return ConsoleAction::kNone;
}

ConsoleAction Console::handle_line(const char* line, char* reply, size_t capacity) {
  if (capacity == 0) return ConsoleAction::kNone;
  reply[0] = '\0';
  while (*line == ' ') ++line;
  char command[kConsoleLineSize];
  std::snprintf(command, sizeof command, "%s", line);
  size_t n = std::strlen(command);
  while (n > 0 && (command[n - 1] == ' ' || command[n - 1] == '\r')) command[--n] = '\0';
  char* rest = std::strchr(command, ' ');
  if (rest) *rest++ = '\0';
  if (command[0] == '\0') return ConsoleAction::kNone;
  if (std::strcmp(command, "help") == 0) {
    std::snprintf(reply, capacity,
                  "OK commands: help version show set save clear reboot link; keys: wifi_ssid "
                  "wifi_password broker mqtt_user mqtt_password robot_id");
  } else if (std::strcmp(command, "version") == 0) {
    std::snprintf(reply, capacity, "OK %s", version_);
  } else if (std::strcmp(command, "show") == 0) {
    std::snprintf(reply, capacity,
                  "OK wifi_ssid=%s wifi_password=%s broker=%s:%u mqtt_user=%s mqtt_password=%s "
                  "robot_id=%s",
                  settings_.wifi_ssid, settings_.wifi_password[0] ? "(set)" : "(none)",
                  settings_.broker_host, static_cast<unsigned>(settings_.broker_port),
                  settings_.mqtt_user, settings_.mqtt_password[0] ? "(set)" : "(none)",
                  settings_.robot_id);
  } else if (std::strcmp(command, "set") == 0) {
    if (rest == nullptr) {
      std::snprintf(reply, capacity, "ERR usage: set KEY VALUE");
      return ConsoleAction::kNone;
    }
    char* value = std::strchr(rest, ' ');
    if (value) {
      *value++ = '\0';
    } else {
      value = rest + std::strlen(rest);  // empty value
    }
    return set(rest, value, reply, capacity);
  } else if (std::strcmp(command, "save") == 0) {
    if (!settings_.complete()) {
      std::snprintf(reply, capacity, "ERR set wifi_ssid, broker and robot_id first");
      return ConsoleAction::kNone;
    }
    std::snprintf(reply, capacity, "OK saved");
    return ConsoleAction::kSave;
  } else if (std::strcmp(command, "clear") == 0) {
    settings_ = Settings();
    std::snprintf(reply, capacity, "OK cleared");
    return ConsoleAction::kClear;
  } else if (std::strcmp(command, "reboot") == 0) {
    std::snprintf(reply, capacity, "OK rebooting");
    return ConsoleAction::kReboot;
  } else if (std::strcmp(command, "link") == 0) {
    std::snprintf(reply, capacity, "OK binary frames from now on");
    return ConsoleAction::kLink;
  } else {
    std::snprintf(reply, capacity, "ERR unknown command '%.32s' (try help)", command);
  }
  return ConsoleAction::kNone;
}

SerialDemux::Event SerialDemux::feed(uint8_t byte) {
  const bool frame = splitter_.feed(byte);
  if (link_mode_) return frame ? Event::kFrame : Event::kNone;
  if (byte == 0) {
    line_size_ = 0;
    line_ok_ = true;
    return frame ? Event::kFrame : Event::kNone;
  }
  if (byte == '\n' || byte == '\r') {
    const bool emit = line_ok_ && line_size_ > 0;
    line_[emit ? line_size_ : 0] = '\0';
    line_size_ = 0;
    line_ok_ = true;
    // A packet's COBS code byte is below 0x20 (the header's reserved field is zero), so a
    // printable line is never the start of a frame: those bytes were console input.
    if (emit) splitter_.reset();
    return emit ? Event::kLine : Event::kNone;
  }
  if (byte < 0x20 || byte > 0x7E || line_size_ + 1 >= sizeof line_) {
    line_ok_ = false;
  } else if (line_ok_) {
    line_[line_size_++] = static_cast<char>(byte);
  }
  return Event::kNone;
}

}  // namespace robotkit
