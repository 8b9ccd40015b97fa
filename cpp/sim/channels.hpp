// Channel names of a run (documented in docs/architecture.md; the Python side
// is py/fgrl/channels.py). Robot names are one path segment; "SIM" is reserved.
#pragma once

#include <string>

namespace fgrl::channels {

inline std::string scan(const std::string &prefix, const std::string &robot) {
  return prefix + "/" + robot + "/SCAN";
}
inline std::string odometry(const std::string &prefix,
                            const std::string &robot) {
  return prefix + "/" + robot + "/ODOM";
}
inline std::string command(const std::string &prefix,
                           const std::string &robot) {
  return prefix + "/" + robot + "/CMD";
}
inline std::string reset(const std::string &prefix) {
  return prefix + "/SIM/RESET";
}
inline std::string status(const std::string &prefix) {
  return prefix + "/SIM/STATUS";
}

} // namespace fgrl::channels
