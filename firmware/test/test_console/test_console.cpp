// The provisioning console and the serial demultiplexer.
#define RK_SUITE "console"
#include <cstring>
#include <string>
#include <vector>

#include "../support/check.h"
#include "robotkit/console.h"

using robotkit::Console;
using robotkit::ConsoleAction;
using robotkit::SerialDemux;
using robotkit::Settings;

namespace {
std::string say(Console& console, const char* line, ConsoleAction* action = nullptr) {
  char reply[robotkit::kConsoleReplySize];
  const ConsoleAction a = console.handle_line(line, reply, sizeof reply);
  if (action) *action = a;
  return reply;
}
bool starts(const std::string& text, const char* prefix) { return text.rfind(prefix, 0) == 0; }
}  // namespace

RK_TEST(provisioning_commands) {
  Settings settings;
  Console console(settings, "robotkit-firmware 0.1.0 pendulum");
  ConsoleAction action;
  RK_CHECK(starts(say(console, "save", &action), "ERR"));  // nothing set yet
  RK_CHECK(action == ConsoleAction::kNone);
  RK_CHECK(starts(say(console, "set wifi_ssid My Home Net"), "OK"));
  RK_CHECK(std::strcmp(settings.wifi_ssid, "My Home Net") == 0);
  RK_CHECK(starts(say(console, "set wifi_password short"), "ERR"));
  RK_CHECK(starts(say(console, "set wifi_password correct horse battery"), "OK"));
  RK_CHECK(starts(say(console, "set broker 192.168.1.20:1884"), "OK"));
  RK_CHECK(std::strcmp(settings.broker_host, "192.168.1.20") == 0 && settings.broker_port == 1884);
  RK_CHECK(starts(say(console, "set broker mqtt.local"), "OK"));
  RK_CHECK(settings.broker_port == 1883);
  RK_CHECK(starts(say(console, "set broker bad host:1"), "ERR"));
  RK_CHECK(starts(say(console, "set broker host:99999"), "ERR"));
  RK_CHECK(starts(say(console, "set robot_id pendulum/01"), "ERR"));
  RK_CHECK(starts(say(console, "set robot_id pendulum-01\r"), "OK"));
  RK_CHECK(std::strcmp(settings.robot_id, "pendulum-01") == 0);
  RK_CHECK(starts(say(console, "set colour blue"), "ERR"));
  RK_CHECK(starts(say(console, "set"), "ERR"));
  const std::string shown = say(console, "show");
  RK_CHECK(shown.find("horse") == std::string::npos);  // passwords are never echoed
  RK_CHECK(shown.find("wifi_password=(set)") != std::string::npos);
  RK_CHECK(shown.find("robot_id=pendulum-01") != std::string::npos);
  RK_CHECK(starts(say(console, "save", &action), "OK") && action == ConsoleAction::kSave);
  RK_CHECK(starts(say(console, "  version"), "OK robotkit-firmware"));
  RK_CHECK(starts(say(console, "link", &action), "OK") && action == ConsoleAction::kLink);
  RK_CHECK(starts(say(console, "reboot", &action), "OK") && action == ConsoleAction::kReboot);
  RK_CHECK(starts(say(console, "frobnicate"), "ERR"));
  RK_CHECK(say(console, "").empty());
  RK_CHECK(starts(say(console, "clear", &action), "OK") && action == ConsoleAction::kClear);
  RK_CHECK(!settings.complete() && settings.wifi_password[0] == '\0');
}

RK_TEST(long_values_are_refused_not_truncated) {
  Settings settings;
  Console console(settings);
  const std::string ssid = "set wifi_ssid " + std::string(33, 'a');
  RK_CHECK(starts(say(console, ssid.c_str()), "ERR"));
  RK_CHECK(settings.wifi_ssid[0] == '\0');
  const std::string huge(1000, 'x');
  RK_CHECK(starts(say(console, huge.c_str()), "ERR"));
}

RK_TEST(demux_separates_lines_and_frames) {
  SerialDemux demux;
  std::vector<std::string> lines;
  int frames = 0;
  const auto feed = [&](const std::vector<uint8_t>& bytes) {
    for (uint8_t b : bytes) {
      const SerialDemux::Event e = demux.feed(b);
      if (e == SerialDemux::Event::kLine) lines.push_back(demux.line());
      if (e == SerialDemux::Event::kFrame) ++frames;
    }
  };
  const std::string text = "show\r\nset robot_id x\n";
  feed(std::vector<uint8_t>(text.begin(), text.end()));
  RK_CHECK(lines.size() == 2 && lines[0] == "show" && lines[1] == "set robot_id x");
  feed({0x00, 0x03, 0x0A, 0x0A, 0x02, 0x41, 0x00});  // a frame holding two \n bytes
  RK_CHECK(frames == 1 && lines.size() == 2);
  feed({0x01, 0xFF, '\n'});  // binary garbage is never a console line
  RK_CHECK(lines.size() == 2);
  demux.enter_link_mode();
  const std::string late = "show\n";
  feed(std::vector<uint8_t>(late.begin(), late.end()));
  feed({0x00});
  RK_CHECK(lines.size() == 2 && demux.link_mode());
}

RK_TEST_MAIN()
