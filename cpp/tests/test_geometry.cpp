#include <gtest/gtest.h>

#include <cmath>

#include "geometry.hpp"

using fgrl::Vec2;

TEST(Geometry, SignedAreaAndWinding) {
  const std::vector<Vec2> ccw = {{0, 0}, {2, 0}, {2, 1}, {0, 1}};
  EXPECT_DOUBLE_EQ(fgrl::signed_area2(ccw), 4.0);
  const std::vector<Vec2> cw(ccw.rbegin(), ccw.rend());
  EXPECT_DOUBLE_EQ(fgrl::signed_area2(cw), -4.0);
  EXPECT_EQ(fgrl::check_convex_polygon(ccw), "");
  EXPECT_EQ(fgrl::check_convex_polygon(cw), "");
}

TEST(Geometry, PointInPolygon) {
  const std::vector<Vec2> u = {{0, 0}, {3, 0}, {3, 3}, {2, 3},
                               {2, 1}, {1, 1}, {1, 3}, {0, 3}};
  EXPECT_TRUE(fgrl::point_in_polygon({0.5, 2}, u));
  EXPECT_FALSE(fgrl::point_in_polygon({1.5, 2}, u)); // in the notch
  EXPECT_FALSE(fgrl::point_in_polygon({4, 1}, u));
  EXPECT_EQ(fgrl::check_closed_loop(u), "");
}

TEST(Geometry, LoopLimits) {
  std::vector<Vec2> many;
  for (int i = 0; i < fgrl::kMaxLoopVertices + 1; ++i) {
    const double a = 2 * M_PI * i / (fgrl::kMaxLoopVertices + 1);
    many.push_back({100 * std::cos(a), 100 * std::sin(a)});
  }
  EXPECT_NE(fgrl::check_closed_loop(many).find("vertices"), std::string::npos);
  EXPECT_NE(fgrl::check_closed_loop({{0, 0}, {1, 0}, {2, 0}}).find("area"),
            std::string::npos);
}
