// What a world is made of, as plain data (the reset message, decoded).
#pragma once

#include <string>
#include <vector>

namespace fgrl {

struct Vec2 {
  double x = 0.0;
  double y = 0.0;
  bool operator==(const Vec2 &o) const { return x == o.x && y == o.y; }
};

enum class ObstacleKind { kConvexPolygon = 1, kClosedLoop = 2, kCircle = 3 };

struct ObstacleSpec {
  ObstacleKind kind = ObstacleKind::kConvexPolygon;
  std::vector<Vec2>
      vertices;        // world frame [m]; a circle's centre is vertices[0]
  double radius = 0.0; // circles only [m]
  bool operator==(const ObstacleSpec &o) const {
    return kind == o.kind && vertices == o.vertices && radius == o.radius;
  }
};

struct RobotStart {
  std::string name;
  double x = 0.0, y = 0.0, yaw = 0.0; // [m], [m], [rad]
  double goal_x = 0.0, goal_y = 0.0;  // [m]
  bool operator==(const RobotStart &o) const {
    return name == o.name && x == o.x && y == o.y && yaw == o.yaw &&
           goal_x == o.goal_x && goal_y == o.goal_y;
  }
};

struct WorldSpec {
  double min_x = 0.0, min_y = 0.0, max_x = 10.0, max_y = 10.0; // arena [m]
  std::vector<ObstacleSpec> obstacles;
  std::vector<RobotStart> robots;
  bool operator==(const WorldSpec &o) const {
    return min_x == o.min_x && min_y == o.min_y && max_x == o.max_x &&
           max_y == o.max_y && obstacles == o.obstacles && robots == o.robots;
  }
};

} // namespace fgrl
