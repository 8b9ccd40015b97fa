#include "geometry.hpp"

#include <cmath>
#include <sstream>

namespace fgrl {
namespace {

double cross(const Vec2 &o, const Vec2 &a, const Vec2 &b) {
  return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
}

bool finite_point(const Vec2 &p) {
  return std::isfinite(p.x) && std::isfinite(p.y) &&
         std::fabs(p.x) <= kMaxCoordinate && std::fabs(p.y) <= kMaxCoordinate;
}

std::string check_points(const std::vector<Vec2> &v) {
  for (size_t i = 0; i < v.size(); ++i) {
    if (!finite_point(v[i])) {
      std::ostringstream s;
      s << "vertex " << i << " is not finite or lies beyond " << kMaxCoordinate
        << " m";
      return s.str();
    }
  }
  for (size_t i = 0; i < v.size(); ++i) {
    const Vec2 &a = v[i];
    const Vec2 &b = v[(i + 1) % v.size()];
    if (std::hypot(b.x - a.x, b.y - a.y) < kMinEdgeLength) {
      std::ostringstream s;
      s << "edge " << i << " is shorter than " << kMinEdgeLength << " m";
      return s.str();
    }
  }
  return "";
}

// Proper or touching intersection of segments ab and cd.
bool segments_intersect(const Vec2 &a, const Vec2 &b, const Vec2 &c,
                        const Vec2 &d) {
  const double d1 = cross(c, d, a), d2 = cross(c, d, b);
  const double d3 = cross(a, b, c), d4 = cross(a, b, d);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) &&
      ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0)))
    return true;
  auto on_segment = [](const Vec2 &p, const Vec2 &q, const Vec2 &r) {
    return std::min(p.x, q.x) <= r.x && r.x <= std::max(p.x, q.x) &&
           std::min(p.y, q.y) <= r.y && r.y <= std::max(p.y, q.y);
  };
  return (d1 == 0 && on_segment(c, d, a)) || (d2 == 0 && on_segment(c, d, b)) ||
         (d3 == 0 && on_segment(a, b, c)) || (d4 == 0 && on_segment(a, b, d));
}

} // namespace

double signed_area2(const std::vector<Vec2> &v) {
  double a = 0.0;
  for (size_t i = 0; i < v.size(); ++i) {
    const Vec2 &p = v[i];
    const Vec2 &q = v[(i + 1) % v.size()];
    a += p.x * q.y - q.x * p.y;
  }
  return a;
}

std::string check_convex_polygon(const std::vector<Vec2> &v) {
  const int n = static_cast<int>(v.size());
  if (n < 3 || n > kMaxPolygonVertices) {
    std::ostringstream s;
    s << "convex polygon has " << n << " vertices; Box2D takes 3 to "
      << kMaxPolygonVertices << " (send larger outlines as closed loops)";
    return s.str();
  }
  if (auto why = check_points(v); !why.empty())
    return why;
  // Every turn the same way and one full turn in all: strictly convex and
  // simple (a pentagram turns the same way at every vertex but twice around).
  int sign = 0;
  double turning = 0.0;
  for (int i = 0; i < n; ++i) {
    const Vec2 &a = v[i];
    const Vec2 &b = v[(i + 1) % n];
    const Vec2 &c = v[(i + 2) % n];
    const double e1x = b.x - a.x, e1y = b.y - a.y, e2x = c.x - b.x,
                 e2y = c.y - b.y;
    const double z = e1x * e2y - e1y * e2x;
    const double scale = std::hypot(e1x, e1y) * std::hypot(e2x, e2y);
    if (std::fabs(z) <= 1e-9 * scale) {
      std::ostringstream s;
      s << "convex polygon has collinear vertices at " << (i + 1) % n;
      return s.str();
    }
    const int here = z > 0 ? 1 : -1;
    if (sign == 0)
      sign = here;
    if (here != sign) {
      std::ostringstream s;
      s << "polygon marked convex is not convex (vertex " << (i + 1) % n
        << " turns the other way); send it as a closed loop";
      return s.str();
    }
    turning += std::atan2(z, e1x * e2x + e1y * e2y);
  }
  if (std::fabs(std::fabs(turning) - 2.0 * M_PI) > 1e-6)
    return "polygon marked convex winds around more than once";
  return "";
}

std::string check_closed_loop(const std::vector<Vec2> &v) {
  const int n = static_cast<int>(v.size());
  if (n < 3 || n > kMaxLoopVertices) {
    std::ostringstream s;
    s << "closed loop has " << n << " vertices; 3 to " << kMaxLoopVertices
      << " are accepted";
    return s.str();
  }
  if (auto why = check_points(v); !why.empty())
    return why;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      const bool adjacent = (j == i + 1) || (i == 0 && j == n - 1);
      if (adjacent)
        continue;
      if (segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n])) {
        std::ostringstream s;
        s << "closed loop intersects itself (edges " << i << " and " << j
          << ")";
        return s.str();
      }
    }
  }
  if (std::fabs(signed_area2(v)) < 1e-9)
    return "closed loop encloses no area";
  return "";
}

bool point_in_polygon(const Vec2 &p, const std::vector<Vec2> &v) {
  bool inside = false;
  for (size_t i = 0, j = v.size() - 1; i < v.size(); j = i++) {
    if ((v[i].y > p.y) != (v[j].y > p.y) &&
        p.x < (v[j].x - v[i].x) * (p.y - v[i].y) / (v[j].y - v[i].y) + v[i].x)
      inside = !inside;
  }
  return inside;
}

std::string check_obstacle(const ObstacleSpec &o) {
  switch (o.kind) {
  case ObstacleKind::kConvexPolygon:
    return check_convex_polygon(o.vertices);
  case ObstacleKind::kClosedLoop:
    return check_closed_loop(o.vertices);
  case ObstacleKind::kCircle:
    if (o.vertices.size() != 1)
      return "circle needs exactly one vertex, its centre";
    if (!finite_point(o.vertices[0]))
      return "circle centre is not finite";
    if (!(std::isfinite(o.radius) && o.radius >= kMinEdgeLength &&
          o.radius <= 1000.0))
      return "circle radius must be in [0.005, 1000] m";
    return "";
  }
  return "unknown obstacle kind";
}

} // namespace fgrl
