// Core speed of the physics: robot-steps per second (one step of Box2D plus
// one 24-beam scan, RAYS rays per beam) among 30 obstacles, one thread, no
// transport. Prints one JSON object on one line.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "world.hpp"

namespace {

fgrl::WorldSpec thirty_boxes(uint64_t seed) {
  fgrl::Rng rng(seed);
  fgrl::WorldSpec spec;
  while (spec.obstacles.size() < 30) {
    const double cx = 0.5 + 9.0 * rng.uniform(), cy = 0.5 + 9.0 * rng.uniform();
    if (std::hypot(cx - 5.0, cy - 5.0) < 1.2)
      continue; // keep the start clear
    const double h = 0.15 + 0.25 * rng.uniform(), a = M_PI * rng.uniform();
    fgrl::ObstacleSpec box;
    for (int k = 0; k < 4; ++k) {
      const double t = a + k * M_PI / 2 + M_PI / 4;
      box.vertices.push_back({cx + h * std::sqrt(2.0) * std::cos(t),
                              cy + h * std::sqrt(2.0) * std::sin(t)});
    }
    spec.obstacles.push_back(box);
  }
  spec.robots.push_back({"bench", 5.0, 5.0, 0.0, 9.5, 9.5});
  return spec;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
      .count();
}

} // namespace

int main(int argc, char **argv) {
  fgrl::LidarConfig lidar;
  const long steps = argc > 1 ? std::atol(argv[1]) : 200000;
  if (argc > 2)
    lidar.rays_per_beam = std::atoi(argv[2]);
  if (steps <= 0 || !fgrl::validate(lidar).empty()) {
    std::fprintf(stderr, "usage: fgrl-sim-bench [STEPS [RAYS_PER_BEAM]]\n");
    return 2;
  }
  const fgrl::RobotProfile profile = *fgrl::robot_profile_by_name("paper");
  const fgrl::WorldSpec spec = thirty_boxes(7);
  std::vector<float> ranges(static_cast<size_t>(lidar.beams));
  double checksum = 0.0;

  // Episodes of 500 steps, as training has them, so the robot keeps moving
  // instead of resting against a wall.
  auto world = std::make_unique<fgrl::World>(spec, profile, lidar, 1);
  const auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < steps; ++i) {
    if (i % 500 == 0)
      world = std::make_unique<fgrl::World>(spec, profile, lidar, i);
    world->set_command(0, 0.6, std::sin(i * 0.01));
    world->step(1.0 / 30.0);
    world->scan(0, ranges.data());
    checksum += ranges[12];
  }
  const double total_s = seconds_since(t0);

  // Scans along a second drive, each state scanned twice, with the culled
  // scan() and with b2World::RayCast for every ray, timed apart: the speed-up
  // of culling on the same states, and a check that both read the same.
  std::vector<float> reference(ranges.size());
  double culled_s = 0.0, unculled_s = 0.0;
  long differing = 0;
  world = std::make_unique<fgrl::World>(spec, profile, lidar, 1);
  for (long i = 0; i < steps; ++i) {
    if (i % 500 == 0)
      world = std::make_unique<fgrl::World>(spec, profile, lidar, i);
    world->set_command(0, 0.6, std::sin(i * 0.01));
    world->step(1.0 / 30.0);
    const auto a = std::chrono::steady_clock::now();
    world->scan(0, ranges.data());
    const auto b = std::chrono::steady_clock::now();
    world->scan_unculled(0, reference.data());
    culled_s += std::chrono::duration<double>(b - a).count();
    unculled_s += seconds_since(b);
    differing += ranges != reference;
  }

  std::printf(
      "{\"core_steps_per_s\": %.0f, \"step_and_scan_us\": %.3f, \"scan_us\": "
      "%.3f, \"unculled_scan_us\": %.3f, \"scans_differing\": %ld, "
      "\"steps\": %ld, \"obstacles\": 30, \"beams\": %d, \"rays_per_beam\": "
      "%d, \"checksum\": %.3f}\n",
      steps / total_s, 1e6 * total_s / steps, 1e6 * culled_s / steps,
      1e6 * unculled_s / steps, differing, steps, lidar.beams,
      lidar.rays_per_beam, checksum);
  return 0;
}
