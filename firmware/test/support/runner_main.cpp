// main() for the Makefile's single native test runner (all suites linked together).
#include "check.h"

int main(int argc, char** argv) { return rk_test::run_all(argc > 1 ? argv[1] : ""); }
