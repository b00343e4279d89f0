// One place for how the C++ tests read what an error says: error_of runs a call and returns the
// message of the exception it throws, so a test can check that the message names what is wrong.
#pragma once

#include <functional>
#include <stdexcept>
#include <string>

namespace workcell::testing {

// The what() of the Error f throws, or "(no exception)" when f returns. An exception of another
// type is not caught: the test fails on it.
template <typename Error = std::exception>
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no exception)";
}

}  // namespace workcell::testing
