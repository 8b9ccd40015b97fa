#include "lcm_node.hpp"

#include <cmath>
#include <cstdio>
#include <random>

#include "channels.hpp"
#include "fgrl_msgs/episode_reset_t.hpp"
#include "fgrl_msgs/sim_status_t.hpp"
#include "fgrl_msgs/velocity_command_t.hpp"
#include "wire_guard.hpp"

namespace fgrl {
namespace {

static_assert(fgrl_msgs::velocity_command_t::MAX_HOLD_STEPS == kMaxHoldSteps,
              "the message and the simulation must agree on the longest hold");

std::string regex_escape(const std::string &s) {
  std::string out;
  for (char c : s) {
    if (std::string("\\^$.|?*+()[]{}").find(c) != std::string::npos)
      out += '\\';
    out += c;
  }
  return out;
}

// The robot segment of "<prefix>/<robot>/CMD".
std::string robot_of(const std::string &channel, const std::string &prefix) {
  const size_t start = prefix.size() + 1;
  const size_t end = channel.rfind('/');
  return end > start ? channel.substr(start, end - start) : std::string();
}

// Decodes exactly one message that fills size bytes (a trailer a keyless
// simulator does not check may follow); false on any mismatch.
template <typename Msg>
bool decode_exact(const void *data, int size, Msg *msg) {
  const int used = msg->decode(data, 0, size);
  return used == size ||
         (used > 0 && used + auth_trailer_size(data, size, used) == size);
}

int64_t wall_microseconds() {
  return static_cast<int64_t>(wall_seconds() * 1e6);
}

// What a refusal says of its sender, for a person reading the warning.
const char *refusal_meaning(Refusal why) {
  switch (why) {
  case Refusal::kUnauthenticated:
    return "not signed: its sender has no key (--auth-key)";
  case Refusal::kBadMac:
    return "its signature does not verify: its sender's key is not this run's, "
           "or the bytes were altered";
  case Refusal::kStale:
    return "signed more than 5 s away from this host's clock: a replay, or "
           "clocks apart (NTP)";
  default:
    return "a replay of a message already accepted";
  }
}

bool to_spec(const fgrl_msgs::episode_reset_t &m, WorldSpec *spec,
             std::string *why) {
  spec->min_x = m.arena_min_x;
  spec->min_y = m.arena_min_y;
  spec->max_x = m.arena_max_x;
  spec->max_y = m.arena_max_y;
  spec->obstacles.resize(m.obstacles.size());
  for (size_t i = 0; i < m.obstacles.size(); ++i) {
    const fgrl_msgs::obstacle_t &o = m.obstacles[i];
    ObstacleSpec &out = spec->obstacles[i];
    switch (o.kind) {
    case fgrl_msgs::obstacle_t::CONVEX_POLYGON:
      out.kind = ObstacleKind::kConvexPolygon;
      break;
    case fgrl_msgs::obstacle_t::CLOSED_LOOP:
      out.kind = ObstacleKind::kClosedLoop;
      break;
    case fgrl_msgs::obstacle_t::CIRCLE:
      out.kind = ObstacleKind::kCircle;
      break;
    default:
      *why = "obstacle " + std::to_string(i) + ": unknown kind " +
             std::to_string(int(o.kind));
      return false;
    }
    out.radius = o.radius;
    out.vertices.resize(o.x.size());
    for (size_t k = 0; k < o.x.size(); ++k)
      out.vertices[k] = Vec2{o.x[k], o.y[k]};
  }
  spec->robots.resize(m.robots.size());
  for (size_t i = 0; i < m.robots.size(); ++i) {
    const fgrl_msgs::robot_start_t &r = m.robots[i];
    spec->robots[i] = RobotStart{r.robot, r.x, r.y, r.yaw, r.goal_x, r.goal_y};
  }
  return true;
}

} // namespace

double wall_seconds() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

SimNode::SimNode(lcm::LCM *lcm, const SimConfig &sim, NodeConfig node)
    : lcm_(lcm), node_(std::move(node)),
      sim_(sim, [this](const Observation &obs) { publish(obs); }),
      reset_channel_(channels::reset(node_.prefix)),
      status_channel_(channels::status(node_.prefix)),
      started_utime_(wall_microseconds()) {
  if (!node_.auth_key.empty())
    auth_ = std::make_unique<MessageAuth>(node_.auth_key);
  const LidarConfig &l = sim.lidar;
  scan_msg_.angle_min = static_cast<float>(l.angle_min());
  scan_msg_.angle_increment = static_cast<float>(l.angle_increment());
  scan_msg_.range_min = static_cast<float>(l.range_min);
  scan_msg_.range_max = static_cast<float>(l.range_max);
  scan_msg_.num_ranges = l.beams;
  scan_msg_.ranges.resize(static_cast<size_t>(l.beams));
  std::random_device entropy;
  instance_ = static_cast<int64_t>(
      ((static_cast<uint64_t>(entropy()) << 32) ^ entropy()) >> 1);
  lcm_->subscribe(regex_escape(reset_channel_), &SimNode::on_reset, this);
  lcm_->subscribe(regex_escape(status_channel_), &SimNode::on_status, this);
  // Commands are subscribed robot by robot as their worlds are built
  // (on_reset): on LCM's multi-port provider an exact channel's socket is bound
  // at once, where a pattern learns a new channel's port only from its
  // publisher's announcement, and the first command would be lost. The pattern
  // stays, for the commands of robots in no world: they are counted and warned
  // about.
  lcm_->subscribe(regex_escape(node_.prefix) + "/[^/]+/CMD",
                  &SimNode::on_stray_command, this);
}

void SimNode::on_stray_command(const lcm::ReceiveBuffer *rbuf,
                               const std::string &channel) {
  if (commanded_.count(robot_of(channel, node_.prefix)) == 0)
    on_command(rbuf, channel);
}

void SimNode::listen_for_commands(const std::vector<std::string> &robots) {
  for (const auto &robot : robots)
    if (commanded_.insert(robot).second)
      lcm_->subscribe(regex_escape(channels::command(node_.prefix, robot)),
                      &SimNode::on_command, this);
}

void SimNode::warn(const std::string &key, const std::string &text) {
  // At most one line per cause every 5 s: a flood of bad input must not flood
  // the log.
  const double now = wall_seconds();
  auto it = last_warning_s_.find(key);
  if (it != last_warning_s_.end() && now - it->second < 5.0)
    return;
  last_warning_s_[key] = now;
  std::fprintf(stderr, "fgrl-sim: warning: %s\n", text.c_str());
}

bool SimNode::admit(const lcm::ReceiveBuffer *rbuf, const std::string &channel,
                    int *size) {
  if (rbuf->data_size > static_cast<uint32_t>(INT32_MAX))
    return false;
  *size = static_cast<int>(rbuf->data_size);
  if (!auth_)
    return true;
  const Refusal why =
      auth_->verify(channel, static_cast<const uint8_t *>(rbuf->data), *size,
                    wall_microseconds(), size);
  if (why == Refusal::kNone)
    return true;
  const RefusalCounts &n = auth_->refused();
  warn(std::string("auth:") + refusal_name(why) + ":" + channel,
       "refused a message on " + channel + ": " + refusal_meaning(why) +
           " (refused so far: " + std::to_string(n.unauthenticated) +
           " unsigned, " + std::to_string(n.bad_mac) + " wrong key, " +
           std::to_string(n.stale) + " stale, " + std::to_string(n.replayed) +
           " replayed)");
  return false;
}

void SimNode::on_reset(const lcm::ReceiveBuffer *rbuf,
                       const std::string &channel) {
  int size = 0;
  if (!admit(rbuf, channel, &size))
    return;
  fgrl_msgs::episode_reset_t msg;
  if (const std::string problem = episode_reset_problem(rbuf->data, size);
      !problem.empty()) {
    // A reset whose episode id can be read is answered, naming the field: its
    // client waits on that id. Bytes of another type are a decode error.
    const auto id = episode_reset_id(rbuf->data, size,
                                     fgrl_msgs::episode_reset_t::getHash());
    if (!id) {
      ++decode_errors_;
      warn("decode:" + channel,
           "undecodable message on " + channel + " dropped");
      return;
    }
    ++node_rejected_resets_;
    warn("reset:" + problem,
         "reset of episode " + std::to_string(*id) + " rejected: " + problem);
    publish_status(fgrl_msgs::sim_status_t::RESET_REJECTED, *id, {}, problem);
    return;
  }
  if (!decode_exact(rbuf->data, size, &msg)) {
    ++decode_errors_;
    warn("decode:" + channel, "undecodable message on " + channel + " dropped");
    return;
  }
  std::vector<std::string> robots;
  std::vector<std::string> foreign;
  for (const auto &r : msg.robots) {
    robots.push_back(r.robot);
    if (!node_.robots.empty() && node_.robots.count(r.robot) == 0)
      foreign.push_back(r.robot);
  }
  if (!foreign.empty() && foreign.size() == robots.size())
    return; // another simulator's world: its answer is the one that counts
  WorldSpec spec;
  std::string why;
  ResetOutcome outcome;
  if (!foreign.empty()) {
    outcome.reason = "robot '" + foreign.front() +
                     "' is not simulated here (--robots); one world cannot "
                     "span two simulators";
    ++node_rejected_resets_;
  } else if (to_spec(msg, &spec, &why)) {
    outcome = sim_.reset(spec, msg.episode_id, static_cast<uint64_t>(msg.seed),
                         wall_seconds());
  } else {
    outcome.reason = why;
    ++node_rejected_resets_;
  }
  if (!outcome.accepted) {
    warn("reset:" + outcome.reason, "reset of episode " +
                                        std::to_string(msg.episode_id) +
                                        " rejected: " + outcome.reason);
  } else if (node_.verbose) {
    std::fprintf(stderr,
                 "fgrl-sim: episode %lld %s (%zu robots, %zu obstacles)\n",
                 static_cast<long long>(msg.episode_id),
                 outcome.repeated ? "re-acknowledged" : "built",
                 spec.robots.size(), spec.obstacles.size());
  }
  if (outcome.accepted)
    listen_for_commands(robots); // before the client hears the world is ready
  publish_status(outcome.accepted ? fgrl_msgs::sim_status_t::RESET_ACCEPTED
                                  : fgrl_msgs::sim_status_t::RESET_REJECTED,
                 msg.episode_id, std::move(robots), outcome.reason);
}

void SimNode::on_status(const lcm::ReceiveBuffer *rbuf,
                        const std::string &channel) {
  if (rbuf->data_size > static_cast<uint32_t>(INT32_MAX))
    return;
  const int whole = static_cast<int>(rbuf->data_size);
  // Our own statuses come back on the bus: not refusals, and no conflict. They
  // are told by their bytes before any check (the instance is inside them).
  fgrl_msgs::sim_status_t msg;
  if (!sim_status_counts_fit(rbuf->data, whole) ||
      msg.decode(rbuf->data, 0, whole) < 0 || msg.instance == instance_)
    return;
  int size = 0; // with a key, only a signed status may stop this simulator
  if (!admit(rbuf, channel, &size) || msg.instance == 0 || !conflict_.empty())
    return;
  // Only a simulator's own heartbeats count, each newer than the last and of
  // this hour: a garbled or replayed status proves nothing.
  const int64_t now = wall_microseconds();
  if (msg.kind != fgrl_msgs::sim_status_t::HEARTBEAT ||
      (msg.clock != "lockstep" && msg.clock != "realtime") ||
      std::llabs(now - msg.utime) > MessageAuth::kWindowUs)
    return;
  int64_t &newest = foreign_heartbeats_[msg.instance];
  if (msg.utime <= newest)
    return;
  newest = msg.utime;
  if (foreign_heartbeats_.size() > 256)
    foreign_heartbeats_.clear(); // a flood of made-up instances: start over
  // Two simulators may share a prefix only when they serve robots apart (a run
  // split over hosts, --robots); otherwise both would answer one robot.
  bool overlap = node_.robots.empty() || msg.served.empty();
  for (const auto &r : msg.served)
    overlap = overlap || node_.robots.count(r) > 0;
  if (!overlap)
    return;
  // The one already serving keeps serving; the newcomer stops at its first
  // heartbeat heard, before a second answer could reach a live run's client.
  const bool they_are_older =
      msg.started_utime < started_utime_ ||
      (msg.started_utime == started_utime_ && msg.instance < instance_);
  if (!they_are_older) {
    if (yielding_.insert(msg.instance).second)
      std::fprintf(stderr,
                   "fgrl-sim: warning: another simulator (instance %lld) "
                   "started on prefix '%s' after this one; it stops, this one "
                   "keeps serving\n",
                   static_cast<long long>(msg.instance), node_.prefix.c_str());
    return;
  }
  conflict_ = "another simulator (instance " + std::to_string(msg.instance) +
              ") already serves prefix '" + node_.prefix +
              "' on this bus: both would answer the same robots (give each "
              "run its own --prefix, or split the robots with --robots); "
              "this one stops";
}

void SimNode::on_command(const lcm::ReceiveBuffer *rbuf,
                         const std::string &channel) {
  int size = 0;
  if (!admit(rbuf, channel, &size))
    return;
  fgrl_msgs::velocity_command_t msg;
  if (!velocity_command_counts_fit(rbuf->data, size) ||
      !decode_exact(rbuf->data, size, &msg)) {
    ++decode_errors_;
    warn("decode:" + channel, "undecodable message on " + channel + " dropped");
    return;
  }
  const std::string robot = robot_of(channel, node_.prefix);
  const std::string bad_string =
      velocity_command_string_problem(rbuf->data, size);
  if (!bad_string.empty()) {
    ++decode_errors_;
    reject_command(robot, "malformed string in " + bad_string);
    return;
  }
  if (msg.robot != robot) {
    ++decode_errors_;
    warn("mismatch:" + channel,
         "command on " + channel + " names robot '" + msg.robot + "', dropped");
    return;
  }
  switch (sim_.command(robot, msg.answers_seq, msg.hold_steps, msg.v, msg.w,
                       wall_seconds())) {
  case CommandOutcome::kUnknownRobot:
    warn("unknown:" + robot,
         "command for robot '" + robot + "', which is in no world, ignored");
    break;
  case CommandOutcome::kRejected:
    reject_command(robot, command_problem(msg));
    break;
  default:
    break;
  }
}

std::string SimNode::command_problem(const fgrl_msgs::velocity_command_t &msg) {
  if (!std::isfinite(msg.v))
    return "v is not finite";
  if (!std::isfinite(msg.w))
    return "w is not finite";
  std::string why = "hold_steps " + std::to_string(msg.hold_steps) +
                    " is outside [1, " + std::to_string(kMaxHoldSteps) + "]";
  if (msg.hold_steps == 0)
    why += " (a zero-initialised command? one step is hold_steps 1)";
  return why;
}

void SimNode::reject_command(const std::string &robot,
                             const std::string &reason) {
  warn("rejected:" + robot,
       "command for robot '" + robot + "' rejected: " + reason);
  // The client hears it too, at most once a second per robot: a client that
  // never fills hold_steps must learn why its robot never moves.
  const double now = wall_seconds();
  double &last = last_command_rejection_s_[robot];
  if (now - last < 1.0)
    return;
  last = now;
  publish_status(fgrl_msgs::sim_status_t::COMMAND_REJECTED, 0, {robot},
                 "command for robot '" + robot + "': " + reason);
}

void SimNode::publish(const Observation &obs) {
  auto scan_it = scan_channels_.find(obs.robot);
  if (scan_it == scan_channels_.end()) {
    scan_it = scan_channels_
                  .emplace(obs.robot, channels::scan(node_.prefix, obs.robot))
                  .first;
    odom_channels_.emplace(obs.robot,
                           channels::odometry(node_.prefix, obs.robot));
  }
  odom_msg_.utime = obs.utime;
  odom_msg_.robot = obs.robot;
  odom_msg_.seq = obs.seq;
  odom_msg_.x = obs.state.x;
  odom_msg_.y = obs.state.y;
  odom_msg_.yaw = obs.state.yaw;
  odom_msg_.v = obs.state.v;
  odom_msg_.w = obs.state.w;
  odom_msg_.in_contact = obs.state.in_contact;
  scan_msg_.utime = obs.utime;
  scan_msg_.robot = obs.robot;
  scan_msg_.seq = obs.seq;
  std::copy(obs.ranges.begin(), obs.ranges.end(), scan_msg_.ranges.begin());
  // Odometry first: a client that has the scan of a seq has its odometry too.
  lcm_->publish(odom_channels_.at(obs.robot), &odom_msg_);
  lcm_->publish(scan_it->second, &scan_msg_);
}

void SimNode::publish_status(int8_t kind, int64_t episode_id,
                             std::vector<std::string> robots,
                             const std::string &reason) {
  const Counters &c = sim_.counters();
  fgrl_msgs::sim_status_t s;
  s.utime = static_cast<int64_t>(wall_seconds() * 1e6);
  s.kind = kind;
  s.episode_id = episode_id;
  s.robots = std::move(robots);
  s.num_robots = static_cast<int32_t>(s.robots.size());
  s.reason = reason;
  s.clock = sim_.config().clock == Clock::kLockstep ? "lockstep" : "realtime";
  s.num_worlds = static_cast<int32_t>(sim_.world_count());
  s.robot_steps = c.robot_steps;
  s.decode_errors = decode_errors_;
  s.rejected_resets = c.rejected_resets + node_rejected_resets_;
  s.rejected_commands = c.rejected_commands;
  s.clamped_commands = c.clamped_commands;
  s.stale_commands = c.stale_commands;
  s.republished_observations = c.republished_observations;
  s.unknown_robot_messages = c.unknown_robot_messages;
  s.expired_worlds = c.expired_worlds;
  s.max_reset_bytes = node_.max_reset_bytes;
  s.instance = instance_;
  s.served.assign(node_.robots.begin(), node_.robots.end());
  s.num_served = static_cast<int32_t>(s.served.size());
  s.started_utime = started_utime_;
  {
    const RefusalCounts n = auth_ ? auth_->refused() : RefusalCounts{};
    s.refused_unauthenticated = n.unauthenticated;
    s.refused_bad_mac = n.bad_mac;
    s.refused_stale = n.stale;
    s.refused_replayed = n.replayed;
  }
  if (!auth_) {
    lcm_->publish(status_channel_, &s);
    return;
  }
  std::vector<uint8_t> encoded(static_cast<size_t>(s.getEncodedSize()));
  s.encode(encoded.data(), 0, static_cast<int>(encoded.size()));
  const auto signed_bytes =
      auth_->sign(status_channel_, encoded.data(),
                  static_cast<int>(encoded.size()), wall_microseconds());
  lcm_->publish(status_channel_, signed_bytes.data(),
                static_cast<unsigned int>(signed_bytes.size()));
}

void SimNode::maybe_heartbeat() {
  const double now = wall_seconds();
  if (now < next_heartbeat_s_)
    return;
  next_heartbeat_s_ = now + node_.heartbeat_s;
  publish_status(fgrl_msgs::sim_status_t::HEARTBEAT, 0, sim_.robot_names(), "");
}

int SimNode::run(const std::atomic<bool> &stop) {
  const bool realtime = sim_.config().clock == Clock::kRealtime;
  const double dt = sim_.config().dt;
  double next_tick = wall_seconds() + dt;
  while (!stop.load()) {
    int timeout_ms = 100;
    if (realtime) {
      double now = wall_seconds();
      if (now >= next_tick) {
        sim_.tick(now);
        next_tick += dt;
        if (now - next_tick > 5 * dt)
          next_tick = now + dt; // fell behind: do not burst
      }
      timeout_ms = std::max(
          0, static_cast<int>(std::ceil((next_tick - wall_seconds()) * 1e3)));
    }
    if (lcm_->handleTimeout(timeout_ms) < 0 && !stop.load()) {
      std::fprintf(stderr, "fgrl-sim: error: the LCM connection failed\n");
      return 1;
    }
    if (!conflict_.empty()) {
      std::fprintf(stderr, "fgrl-sim: error: %s\n", conflict_.c_str());
      return 3;
    }
    maybe_heartbeat();
    const double now = wall_seconds();
    if (now >= next_expiry_check_s_) {
      next_expiry_check_s_ = now + 0.1; // docs/simulator.md: within 0.1 s
      if (const size_t ended = sim_.expire(now); ended > 0 && node_.verbose)
        std::fprintf(stderr, "fgrl-sim: %zu idle world(s) ended\n", ended);
    }
  }
  publish_status(fgrl_msgs::sim_status_t::SHUTDOWN, 0, sim_.robot_names(), "");
  return 0;
}

} // namespace fgrl
