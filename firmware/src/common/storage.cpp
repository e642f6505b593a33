#include "common/storage.h"

#include <Preferences.h>

namespace board {

namespace {
constexpr const char* kNamespace = "robotkit";

void read(Preferences& prefs, const char* key, char* out, size_t capacity) {
  out[0] = '\0';
  prefs.getString(key, out, capacity);
}
}  // namespace

bool Storage::load_settings(robotkit::Settings& s) {
  Preferences prefs;
  if (!prefs.begin(kNamespace, /*readOnly=*/true)) return false;
  read(prefs, "wifi_ssid", s.wifi_ssid, sizeof s.wifi_ssid);
  read(prefs, "wifi_pass", s.wifi_password, sizeof s.wifi_password);
  read(prefs, "broker", s.broker_host, sizeof s.broker_host);
  s.broker_port = prefs.getUShort("port", 1883);
  read(prefs, "mqtt_user", s.mqtt_user, sizeof s.mqtt_user);
  read(prefs, "mqtt_pass", s.mqtt_password, sizeof s.mqtt_password);
  read(prefs, "robot_id", s.robot_id, sizeof s.robot_id);
  prefs.end();
  return s.complete();
}

bool Storage::save_settings(const robotkit::Settings& s) {
  Preferences prefs;
  if (!prefs.begin(kNamespace, /*readOnly=*/false)) return false;
  bool ok = prefs.putString("wifi_ssid", s.wifi_ssid) > 0;
  prefs.putString("wifi_pass", s.wifi_password);  // 0 bytes written for an open network
  ok = ok && prefs.putString("broker", s.broker_host) > 0;
  prefs.putUShort("port", s.broker_port);
  prefs.putString("mqtt_user", s.mqtt_user);
  prefs.putString("mqtt_pass", s.mqtt_password);
  ok = ok && prefs.putString("robot_id", s.robot_id) > 0;
  prefs.end();
  return ok;
}

void Storage::clear_settings() {
  Preferences prefs;
  if (!prefs.begin(kNamespace, /*readOnly=*/false)) return;
  for (const char* key : {"wifi_ssid", "wifi_pass", "broker", "port", "mqtt_user", "mqtt_pass",
                          "robot_id"}) {
    prefs.remove(key);
  }
  prefs.end();
}

size_t Storage::load_calibration(uint8_t* out, size_t capacity) {
  Preferences prefs;
  if (!prefs.begin(kNamespace, /*readOnly=*/true)) return 0;
  const size_t size = prefs.getBytesLength("calibration");
  const size_t read_size = size <= capacity ? prefs.getBytes("calibration", out, size) : 0;
  prefs.end();
  return read_size;
}

bool Storage::save(const uint8_t* record, size_t size) {
  Preferences prefs;
  if (!prefs.begin(kNamespace, /*readOnly=*/false)) return false;
  const bool ok = prefs.putBytes("calibration", record, size) == size;
  prefs.end();
  return ok;
}

}  // namespace board
