// The rules of the clocks: when worlds step, which commands count, what is
// republished, what survives a rejected reset.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "simulation.hpp"

using fgrl::Clock;
using fgrl::CommandOutcome;
using fgrl::Observation;
using fgrl::SimConfig;
using fgrl::Simulation;
using fgrl::WorldSpec;

namespace {

SimConfig config(Clock clock = Clock::kLockstep) {
  SimConfig c;
  c.profile = *fgrl::robot_profile_by_name("paper");
  c.clock = clock;
  return c;
}

WorldSpec world_of(std::vector<std::string> robots) {
  WorldSpec spec;
  double x = 2.0;
  for (const auto &r : robots) {
    spec.robots.push_back({r, x, 5.0, 0.0, 9.0, 9.0});
    x += 2.0;
  }
  return spec;
}

struct Recorder {
  std::vector<Observation> seen;
  Simulation::Emit emit() {
    return [this](const Observation &o) { seen.push_back(o); };
  }
};

} // namespace

TEST(Lockstep, StepsWhenAnsweredAndRepublishesARepeat) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 0.0).accepted);
  ASSERT_EQ(rec.seen.size(), 1u);
  const int64_t s0 = rec.seen[0].seq;
  EXPECT_EQ(rec.seen[0].utime, std::llround(s0 * 1e6 / 30.0));

  EXPECT_EQ(sim.command("a", s0, 1, 0.5, 0.0, 0.0), CommandOutcome::kStepped);
  ASSERT_EQ(rec.seen.size(), 2u);
  EXPECT_EQ(rec.seen[1].seq, s0 + 1);
  EXPECT_GT(rec.seen[1].state.x, 2.0);

  // The observation s0 + 1 was lost: the client repeats its command.
  EXPECT_EQ(sim.command("a", s0, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kRepublished);
  ASSERT_EQ(rec.seen.size(), 3u);
  EXPECT_EQ(rec.seen[2].seq, s0 + 1);
  EXPECT_EQ(rec.seen[2].state.x, rec.seen[1].state.x);
  EXPECT_EQ(rec.seen[2].ranges, rec.seen[1].ranges);
  EXPECT_EQ(sim.counters().republished_observations, 1);

  EXPECT_EQ(sim.command("a", s0 + 1, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStepped);
  EXPECT_EQ(sim.command("a", s0, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStale); // two behind
  EXPECT_EQ(sim.command("a", s0 + 7, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStale); // the future
  EXPECT_EQ(sim.counters().stale_commands, 2);
  EXPECT_EQ(sim.counters().robot_steps, 2);
}

TEST(Lockstep, AWorldWaitsForAllItsRobots) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a", "b"}), 1, 0, 0.0).accepted);
  ASSERT_EQ(rec.seen.size(), 2u);
  const int64_t s0 = rec.seen[0].seq;
  EXPECT_EQ(sim.command("a", s0, 1, 0.5, 0.0, 0.0), CommandOutcome::kWaiting);
  EXPECT_EQ(sim.command("a", s0, 1, 0.9, 0.0, 0.0),
            CommandOutcome::kStale); // already answered
  EXPECT_EQ(rec.seen.size(), 2u);
  EXPECT_EQ(sim.command("b", s0, 1, 0.0, 1.0, 0.0), CommandOutcome::kStepped);
  ASSERT_EQ(rec.seen.size(), 4u);
  EXPECT_NEAR(rec.seen[2].state.v, 0.5,
              1e-4); // the first command held, not the stale one
  EXPECT_NEAR(rec.seen[3].state.w, 1.0, 1e-4);
}

TEST(Lockstep, AHeldCommandStepsAsOftenAsThatManySingleOnes) {
  Recorder held, single;
  Simulation a(config(), held.emit()), b(config(), single.emit());
  ASSERT_TRUE(a.reset(world_of({"a"}), 1, 7, 0.0).accepted);
  ASSERT_TRUE(b.reset(world_of({"a"}), 1, 7, 0.0).accepted);
  const int64_t s0 = held.seen[0].seq;
  EXPECT_EQ(a.command("a", s0, 3, 0.4, 0.7, 0.0), CommandOutcome::kStepped);
  for (int k = 0; k < 3; ++k)
    ASSERT_EQ(b.command("a", s0 + k, 1, 0.4, 0.7, 0.0),
              CommandOutcome::kStepped);
  ASSERT_EQ(held.seen.size(), 4u); // every step of the hold is published
  for (size_t k = 1; k < 4; ++k) {
    EXPECT_EQ(held.seen[k].seq, s0 + static_cast<int64_t>(k));
    EXPECT_EQ(held.seen[k].state.x, single.seen[k].state.x); // bit for bit
    EXPECT_EQ(held.seen[k].state.yaw, single.seen[k].state.yaw);
    EXPECT_EQ(held.seen[k].ranges, single.seen[k].ranges);
  }
  // The last observation of the hold was lost: the command again republishes
  // it.
  EXPECT_EQ(a.command("a", s0, 3, 0.4, 0.7, 0.0), CommandOutcome::kRepublished);
  EXPECT_EQ(held.seen.back().seq, s0 + 3);
  EXPECT_EQ(a.command("a", s0 + 1, 1, 0.4, 0.7, 0.0),
            CommandOutcome::kStale); // inside the hold: already answered
  EXPECT_EQ(a.command("a", s0 + 3, 1, 0.0, 0.0, 0.0), CommandOutcome::kStepped);
  EXPECT_EQ(a.counters().robot_steps, 4);
}

TEST(Lockstep, AHoldAnswersForItsRobotWhileTheOthersAnswerEachStep) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a", "b"}), 1, 0, 0.0).accepted);
  const int64_t s0 = rec.seen[0].seq;
  EXPECT_EQ(sim.command("a", s0, 3, 0.5, 0.0, 0.0), CommandOutcome::kWaiting);
  for (int64_t k = 0; k < 3; ++k)
    EXPECT_EQ(sim.command("b", s0 + k, 1, 0.0, 1.0, 0.0),
              CommandOutcome::kStepped)
        << k;
  // The hold is spent: the world now waits for a again.
  EXPECT_EQ(sim.command("b", s0 + 3, 1, 0.0, 1.0, 0.0),
            CommandOutcome::kWaiting);
  EXPECT_EQ(sim.counters().robot_steps, 6);
  EXPECT_EQ(sim.command("a", s0 + 3, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStepped);
}

TEST(Lockstep, IndependentWorldsDoNotWaitForEachOther) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 0.0).accepted);
  ASSERT_TRUE(sim.reset(world_of({"b"}), 2, 0, 0.0).accepted);
  EXPECT_EQ(sim.world_count(), 2u);
  EXPECT_EQ(sim.command("a", rec.seen[0].seq, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStepped);
}

TEST(Lockstep, BadCommands) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 0.0).accepted);
  const int64_t s0 = rec.seen[0].seq;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(sim.command("ghost", s0, 1, 0.1, 0.0, 0.0),
            CommandOutcome::kUnknownRobot);
  EXPECT_EQ(sim.command("a", s0, 1, nan, 0.0, 0.0), CommandOutcome::kRejected);
  EXPECT_EQ(sim.command("a", s0, 1, 0.1, inf, 0.0), CommandOutcome::kRejected);
  for (int32_t hold : {0, -1, fgrl::kMaxHoldSteps + 1})
    EXPECT_EQ(sim.command("a", s0, hold, 0.1, 0.0, 0.0),
              CommandOutcome::kRejected)
        << hold;
  EXPECT_EQ(sim.counters().rejected_commands, 5);
  EXPECT_EQ(sim.counters().unknown_robot_messages, 1);
  EXPECT_EQ(sim.counters().robot_steps, 0);
  // Out of limits: clamped, and the world steps with the limit.
  EXPECT_EQ(sim.command("a", s0, 1, 5.0, -9.0, 0.0), CommandOutcome::kStepped);
  EXPECT_EQ(sim.counters().clamped_commands, 1);
  EXPECT_NEAR(rec.seen.back().state.v, 1.0, 1e-4);
  EXPECT_NEAR(rec.seen.back().state.w, -1.0, 1e-4);
}

TEST(Reset, RejectedResetLeavesEveryWorldServing) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 0.0).accepted);
  WorldSpec bad = world_of({"a"});
  bad.robots[0].goal_x = 99.0;
  const auto outcome = sim.reset(bad, 2, 0, 0.0);
  EXPECT_FALSE(outcome.accepted);
  EXPECT_NE(outcome.reason.find("goal"), std::string::npos);
  EXPECT_EQ(sim.counters().rejected_resets, 1);
  EXPECT_EQ(sim.command("a", rec.seen[0].seq, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStepped);
}

TEST(Reset, RepeatedResetIsAcknowledgedNotRebuilt) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 7, 0, 0.0).accepted);
  ASSERT_EQ(sim.command("a", rec.seen[0].seq, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStepped);
  const Observation current = rec.seen.back();
  const auto again = sim.reset(world_of({"a"}), 7, 0, 0.0);
  EXPECT_TRUE(again.accepted);
  EXPECT_TRUE(again.repeated);
  EXPECT_EQ(rec.seen.back().seq, current.seq);
  EXPECT_EQ(rec.seen.back().state.x, current.state.x);
  // The same id with another world or seed is a new episode, not a
  // retransmission.
  EXPECT_FALSE(sim.reset(world_of({"a"}), 7, 1, 0.0).repeated);
  WorldSpec moved = world_of({"a"});
  moved.robots[0].x = 3.0;
  EXPECT_FALSE(sim.reset(moved, 7, 1, 0.0).repeated);
}

TEST(Reset, SequenceNumbersOnlyGrowAcrossEpisodes) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 0.0).accepted);
  const int64_t first = rec.seen[0].seq;
  ASSERT_EQ(sim.command("a", first, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStepped);
  ASSERT_TRUE(sim.reset(world_of({"a"}), 2, 0, 0.0).accepted);
  const int64_t second = rec.seen.back().seq;
  EXPECT_GT(second, first + 1);
  // A late command from the old episode cannot move the new one.
  EXPECT_EQ(sim.command("a", first + 1, 1, 0.5, 0.0, 0.0),
            CommandOutcome::kStale);
  EXPECT_EQ(rec.seen.back().state.x, 2.0);
}

TEST(Reset, AWorldReplacesEveryWorldHoldingItsRobots) {
  Recorder rec;
  Simulation sim(config(), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a", "b"}), 1, 0, 0.0).accepted);
  ASSERT_TRUE(sim.reset(world_of({"a"}), 2, 0, 0.0).accepted);
  EXPECT_EQ(sim.world_count(), 1u);
  EXPECT_EQ(sim.command("b", 0, 1, 0.1, 0.0, 0.0),
            CommandOutcome::kUnknownRobot);
  EXPECT_EQ(sim.robot_names(), std::vector<std::string>{"a"});
}

TEST(Realtime, TicksAtTheRateAndTheDeadmanStopsSilentRobots) {
  Recorder rec;
  Simulation sim(config(Clock::kRealtime), rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 100.0).accepted);
  const int64_t s0 = rec.seen[0].seq;
  EXPECT_EQ(rec.seen[0].utime, 100000000); // wall clock in realtime
  EXPECT_EQ(sim.command("a", s0, 1, 0.5, 0.0, 100.0),
            CommandOutcome::kAccepted);
  EXPECT_EQ(sim.command("a", s0, 1, 0.6, 0.0, 100.0),
            CommandOutcome::kAccepted); // latest holds
  sim.tick(100.1);
  EXPECT_EQ(rec.seen.back().seq, s0 + 1);
  EXPECT_NEAR(rec.seen.back().state.v, 0.6, 1e-4);
  sim.tick(100.4);
  EXPECT_NEAR(rec.seen.back().state.v, 0.6, 1e-4);
  sim.tick(100.7); // 0.7 s without a command
  EXPECT_NEAR(rec.seen.back().state.v, 0.0, 1e-6);
  EXPECT_EQ(rec.seen.back().seq, s0 + 3);
}

TEST(Config, UnusableConfigurationIsRefused) {
  SimConfig c = config();
  c.dt = 0.0;
  EXPECT_THROW(Simulation(c, [](const Observation &) {}),
               std::invalid_argument);
  c = config();
  c.lidar.beams = 0;
  EXPECT_THROW(Simulation(c, [](const Observation &) {}),
               std::invalid_argument);
}

TEST(WorldLife, AWorldNobodyCommandsIsEndedAfterTheTimeout) {
  Recorder rec;
  SimConfig c = config();
  c.world_timeout = 10.0;
  Simulation sim(c, rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"idle"}), 1, 0, 0.0).accepted);
  ASSERT_TRUE(sim.reset(world_of({"busy"}), 2, 0, 0.0).accepted);
  const int64_t busy_seq = rec.seen.back().seq;
  EXPECT_EQ(sim.command("busy", busy_seq, 1, 0.5, 0.0, 8.0),
            CommandOutcome::kStepped);
  EXPECT_EQ(sim.expire(9.0), 0u);  // neither is older than 10 s
  EXPECT_EQ(sim.expire(12.0), 1u); // idle since its reset at 0 s
  EXPECT_EQ(sim.world_count(), 1u);
  EXPECT_EQ(sim.counters().expired_worlds, 1);
  EXPECT_EQ(sim.command("idle", 0, 1, 0.5, 0.0, 12.0),
            CommandOutcome::kUnknownRobot);
  EXPECT_EQ(sim.robot_names(), std::vector<std::string>{"busy"});
  // A new episode of the ended robot goes on with larger seq numbers.
  const int64_t before = rec.seen.front().seq;
  ASSERT_TRUE(sim.reset(world_of({"idle"}), 3, 0, 12.0).accepted);
  EXPECT_GT(rec.seen.back().seq, before);
  EXPECT_EQ(sim.expire(30.0), 2u);
}

TEST(WorldLife, ATimeoutOfZeroKeepsWorldsForever) {
  Recorder rec;
  SimConfig c = config();
  c.world_timeout = 0.0;
  Simulation sim(c, rec.emit());
  ASSERT_TRUE(sim.reset(world_of({"a"}), 1, 0, 0.0).accepted);
  EXPECT_EQ(sim.expire(1e9), 0u);
  EXPECT_EQ(sim.world_count(), 1u);
}
