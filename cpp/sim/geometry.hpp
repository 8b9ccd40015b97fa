// Checks on obstacle footprints before they reach Box2D, which would otherwise
// silently replace a bad polygon by its hull (or a unit box) or assert.
#pragma once

#include <string>
#include <vector>

#include "world_spec.hpp"

namespace fgrl {

// Limits of what one reset may ask for.
inline constexpr int kMaxPolygonVertices =
    8; // Box2D 2.4's b2_maxPolygonVertices
inline constexpr int kMaxLoopVertices = 1024;
inline constexpr int kMaxObstacles = 10000;
inline constexpr int kMaxRobotsPerWorld = 64;
inline constexpr double kMaxCoordinate =
    1.0e4; // [m]; float32 keeps 1 mm out there
inline constexpr double kMinEdgeLength = 0.005; // [m]; Box2D's b2_linearSlop

// Twice the signed area; positive for counter-clockwise vertices.
double signed_area2(const std::vector<Vec2> &v);

// Empty when the vertices form a strictly convex polygon Box2D can take
// as given, else why not.
std::string check_convex_polygon(const std::vector<Vec2> &v);

// Empty when the vertices form a simple closed loop, else why not.
std::string check_closed_loop(const std::vector<Vec2> &v);

// Whether p lies inside the closed polygon v (even-odd rule).
bool point_in_polygon(const Vec2 &p, const std::vector<Vec2> &v);

// Empty when every field of the obstacle is usable, else why not.
std::string check_obstacle(const ObstacleSpec &o);

} // namespace fgrl
