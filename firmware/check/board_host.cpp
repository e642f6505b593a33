// A pendulum board on stdin/stdout: the firmware's Session, console and serial framing
// (lib/) over a crude simulated plant, in real time. tests/test_firmware_session.py runs the
// Python host SDK (robotkit.devices.remote over robotkit's serial transport) against it on
// a pseudo-terminal: the board's protocol side, end to end, without a board.
#include <poll.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>

#include "robotkit/console.h"
#include "robotkit/framing.h"
#include "robotkit/session.h"

namespace {

int64_t now_us() {
  using namespace std::chrono;
  return duration_cast<microseconds>(steady_clock::now().time_since_epoch()).count();
}

// The arm goes where the servo is told; the pendulum turns slowly (0.1 rev/s).
struct Plant final : robotkit::PendulumHardware {
  double command = 0.0;
  int64_t start_us = now_us();
  int32_t read_encoder() override {
    return static_cast<int32_t>(((now_us() - start_us) / 9766) % 1024);  // 1024 counts / 10 s
  }
  int32_t read_arm() override { return static_cast<int32_t>((command + 1.0) / 2.0 * 4095 + 0.5); }
  void write_servo(double value) override { command = value; }
};

struct Line final : robotkit::Outbox {
  void send(robotkit::Channel, const uint8_t* packet, size_t size) override {
    uint8_t frame[robotkit::kMaxSerialFrame];
    const size_t n = robotkit::frame_packet(packet, size, frame, sizeof frame);
    if (n > 0 && write(STDOUT_FILENO, frame, n) < 0) _exit(1);
  }
};

}  // namespace

int main() {
  Plant plant;
  robotkit::PendulumPort port(plant);
  Line line;
  robotkit::Session session(port, line);
  robotkit::Settings settings;
  robotkit::Console console(settings, "robotkit-firmware board-host pendulum");
  robotkit::SerialDemux demux;
  const char banner[] = "robotkit-firmware board-host pendulum console (help for commands)\n";
  if (write(STDOUT_FILENO, banner, sizeof banner - 1) < 0) return 1;
  uint8_t buffer[512];
  while (true) {
    pollfd in{STDIN_FILENO, POLLIN, 0};
    if (poll(&in, 1, 1) > 0) {
      const ssize_t n = read(STDIN_FILENO, buffer, sizeof buffer);
      if (n <= 0) return 0;  // the host closed the line
      for (ssize_t i = 0; i < n; ++i) {
        const robotkit::SerialDemux::Event event = demux.feed(buffer[i]);
        if (event == robotkit::SerialDemux::Event::kLine) {
          char reply[robotkit::kConsoleReplySize];
          console.handle_line(demux.line(), reply, sizeof reply);
          std::printf("%s\n", reply);
          std::fflush(stdout);
        } else if (event == robotkit::SerialDemux::Event::kFrame) {
          uint8_t packet[robotkit::protocol::kMaxEncodedFrame];
          size_t size = 0;
          if (!robotkit::cobs_decode(demux.frame(), demux.frame_size(), packet, sizeof packet,
                                     &size)) {
            continue;
          }
          const uint32_t accepted = session.codec().accepted();
          session.on_packet(packet, size, now_us());
          if (session.codec().accepted() != accepted) demux.enter_link_mode();
        }
      }
    }
    session.poll(now_us());
  }
}
