// Robot and sensor configuration: plain data, no physics, no transport.
#pragma once

#include <optional>
#include <string>
#include <vector>

namespace fgrl {

// A differential-drive robot modelled as a disc.
struct RobotProfile {
  std::string name = "paper";
  double radius = 0.2; // [m]
  double v_min = 0.0;  // [m/s]
  double v_max = 1.0;  // [m/s]
  double w_max = 1.0;  // [rad/s], symmetric: w in [-w_max, w_max]
  // How fast the drive follows a command; 0: at once (a kinematic robot, the
  // default). A real robot's wheels take time to reverse a turn.
  double accel_v = 0.0; // [m/s^2]
  double accel_w = 0.0; // [rad/s^2]
};

// The paper's action limits (v in [0, 1] m/s, w in [-1, 1] rad/s) and the
// TurtleBot3 Burger (docs/contract.md).
std::optional<RobotProfile> robot_profile_by_name(const std::string &name);
std::vector<std::string> robot_profile_names();

// The most rays per beam (fgrl.task.config.MAX_RAYS_PER_BEAM says the same).
inline constexpr int kMaxRaysPerBeam = 64;

// A planar LiDAR mounted at the robot's centre.
struct LidarConfig {
  int beams = 24;
  double fov = 3.14159265358979323846; // [rad], centred on the robot's heading
  double range_min = 0.0;              // [m]
  double range_max = 3.5;              // [m]; a beam with no return reads this
  double noise_std = 0.0;              // [m], Gaussian noise on every return
  double dropout = 0.0; // probability that a beam reads range_max
  // Rays cast across each beam's sector (its angle +- half the beam spacing);
  // the beam reads the nearest of their hits. 1: one ray at the beam's angle,
  // blind to a thin obstacle (a shelf leg, the end of a partition) between two
  // beams. 8 rays over a 24-beam half circle are 1 degree apart, the sampling
  // of a TurtleBot3's LDS, whose sector minimum the bridge takes likewise
  // (docs/simulator.md). The sensor's one description is Python's
  // fgrl.task.config.TaskConfig: tests/test_sensor_contract.py holds these
  // defaults to it.
  int rays_per_beam = 8;

  // Beam 0 points to the robot's right, the last to its left (REP 103).
  double angle_min() const { return -fov / 2.0; }
  double angle_increment() const { return beams > 1 ? fov / (beams - 1) : 0.0; }
};

// Empty when the configuration is usable, else the reason it is not.
std::string validate(const RobotProfile &profile);
std::string validate(const LidarConfig &lidar);

} // namespace fgrl
