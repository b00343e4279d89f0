// The LCM URL a C++ process uses when it is not given --lcm-url: $LCM_DEFAULT_URL if set and not
// empty, else the workcell default (ttl=0: nothing leaves the host). This is liblcm's own order
// for lcm_create(NULL), and workcell.bus.default_url() in Python; the process resolves it itself
// so that it can print the URL it opened.
#pragma once

#include <cstdlib>
#include <string>

namespace workcell {

inline constexpr const char* kDefaultLcmUrl = "udpm://239.255.76.67:7667?ttl=0";

inline std::string default_lcm_url() {
  const char* from_environment = std::getenv("LCM_DEFAULT_URL");
  return (from_environment != nullptr && *from_environment != '\0') ? from_environment : kDefaultLcmUrl;
}

}  // namespace workcell
