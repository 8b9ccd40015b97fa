#include "robot_profile.hpp"

#include <cmath>

namespace fgrl {

std::optional<RobotProfile> robot_profile_by_name(const std::string &name) {
  if (name == "paper")
    return RobotProfile{"paper", 0.2, 0.0, 1.0, 1.0};
  if (name == "burger")
    return RobotProfile{"burger", 0.105, 0.0, 0.22, 2.84};
  return std::nullopt;
}

std::vector<std::string> robot_profile_names() { return {"paper", "burger"}; }

std::string validate(const RobotProfile &p) {
  if (!(std::isfinite(p.radius) && p.radius > 0.0 && p.radius <= 10.0))
    return "robot radius must be in (0, 10] m";
  if (!(std::isfinite(p.v_min) && std::isfinite(p.v_max) && p.v_min <= p.v_max))
    return "robot v_min must not exceed v_max";
  if (!(std::isfinite(p.w_max) && p.w_max >= 0.0))
    return "robot w_max must be >= 0";
  if (!(std::isfinite(p.accel_v) && p.accel_v >= 0.0 &&
        std::isfinite(p.accel_w) && p.accel_w >= 0.0))
    return "robot accelerations must be >= 0 (0: unlimited)";
  return "";
}

std::string validate(const LidarConfig &l) {
  if (l.beams < 1 || l.beams > 4096)
    return "lidar beams must be in [1, 4096]";
  if (!(std::isfinite(l.fov) && l.fov > 0.0 && l.fov <= 2.0 * M_PI))
    return "lidar field of view must be in (0, 360] degrees";
  if (!(std::isfinite(l.range_max) && l.range_max > 0.0 &&
        l.range_max <= 1000.0))
    return "lidar range_max must be in (0, 1000] m";
  if (!(std::isfinite(l.range_min) && l.range_min >= 0.0 &&
        l.range_min < l.range_max))
    return "lidar range_min must be in [0, range_max)";
  if (!(std::isfinite(l.noise_std) && l.noise_std >= 0.0))
    return "lidar noise_std must be >= 0";
  if (!(std::isfinite(l.dropout) && l.dropout >= 0.0 && l.dropout <= 1.0))
    return "lidar dropout must be in [0, 1]";
  if (l.rays_per_beam < 1 || l.rays_per_beam > kMaxRaysPerBeam)
    return "lidar rays_per_beam must be in [1, " +
           std::to_string(kMaxRaysPerBeam) + "]";
  return "";
}

} // namespace fgrl
