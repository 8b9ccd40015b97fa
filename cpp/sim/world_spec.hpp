// What a world is made of, as plain data (the reset message, decoded).
#pragma once

#include <string>
#include <vector>

namespace fgrl {

struct Vec2 {
  double x = 0.0;
  double y = 0.0;
};

enum class ObstacleKind { kConvexPolygon = 1, kClosedLoop = 2, kCircle = 3 };

struct ObstacleSpec {
  ObstacleKind kind = ObstacleKind::kConvexPolygon;
  std::vector<Vec2> vertices;  // world frame [m]; a circle's centre is vertices[0]
  double radius = 0.0;         // circles only [m]
};

struct RobotStart {
  std::string name;
  double x = 0.0, y = 0.0, yaw = 0.0;  // [m], [m], [rad]
  double goal_x = 0.0, goal_y = 0.0;   // [m]
};

struct WorldSpec {
  double min_x = 0.0, min_y = 0.0, max_x = 10.0, max_y = 10.0;  // arena [m]
  std::vector<ObstacleSpec> obstacles;
  std::vector<RobotStart> robots;
};

}  // namespace fgrl
