// The firmware's provisioning console on stdin/stdout, for testing `robotkit flash`'s
// provisioning against the real console code (tests/test_firmware_flash.py). On `save` it
// reports what the board would write to NVS on stderr.
#include <cstdio>

#include "robotkit/console.h"

int main() {
  robotkit::Settings settings;
  robotkit::Console console(settings, "robotkit-firmware host-console");
  robotkit::SerialDemux demux;
  std::printf("robotkit-firmware host-console (help for commands)\n");
  std::fflush(stdout);
  int c;
  while ((c = std::getchar()) != EOF) {
    if (demux.feed(static_cast<uint8_t>(c)) != robotkit::SerialDemux::Event::kLine) continue;
    char reply[robotkit::kConsoleReplySize];
    const robotkit::ConsoleAction action = console.handle_line(demux.line(), reply, sizeof reply);
    if (reply[0] != '\0') std::printf("%s\n", reply);
    std::fflush(stdout);
    if (action == robotkit::ConsoleAction::kSave) {
      std::fprintf(stderr, "NVS wifi_ssid=%s|wifi_password=%s|broker=%s:%u|mqtt_user=%s|"
                   "mqtt_password=%s|robot_id=%s\n",
                   settings.wifi_ssid, settings.wifi_password, settings.broker_host,
                   static_cast<unsigned>(settings.broker_port), settings.mqtt_user,
                   settings.mqtt_password, settings.robot_id);
      std::fflush(stderr);
    }
    if (action == robotkit::ConsoleAction::kReboot) return 0;
  }
  return 0;
}
