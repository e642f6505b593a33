"""PlatformIO runner for the self-written test framework (test/support/check.h).

Each suite prints ``PASS suite/name`` or ``FAIL suite/name: file:line: what`` and a final
``SUMMARY`` line; this maps them onto PlatformIO's test cases (``pio test -e native``).
"""

from platformio.public import TestCase, TestCaseSource, TestRunnerBase, TestStatus


class CustomTestRunner(TestRunnerBase):
    def on_testing_line_output(self, line: str) -> None:
        print(line, end="")
        text = line.strip()
        if text.startswith("PASS "):
            self.test_suite.add_case(TestCase(name=text[5:], status=TestStatus.PASSED))
        elif text.startswith("FAIL "):
            name, _, detail = text[5:].partition(": ")
            where = detail.split(": ", 1)[0]
            file, _, number = where.rpartition(":")
            source = TestCaseSource(file, int(number)) if number.isdigit() else None
            self.test_suite.add_case(
                TestCase(name=name, status=TestStatus.FAILED, message=detail, source=source)
            )
        elif text.startswith("SUMMARY "):
            self.test_suite.on_finish()
