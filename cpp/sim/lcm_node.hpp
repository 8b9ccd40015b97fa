// The thin LCM layer around Simulation: decodes resets and commands, publishes
// scans, odometry and status. All physics and clock rules live in Simulation.
#pragma once

#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <set>
#include <string>

#include <lcm/lcm-cpp.hpp>

#include "fgrl_msgs/laser_scan_t.hpp"
#include "fgrl_msgs/odometry_t.hpp"
#include "fgrl_msgs/velocity_command_t.hpp"
#include "message_auth.hpp"
#include "simulation.hpp"

namespace fgrl {

struct NodeConfig {
  std::string prefix = "fgrl";
  double heartbeat_s = 1.0; // [s] between status heartbeats
  bool verbose = false;
  // When not empty, only these robots are simulated here: resets naming none of
  // them are another simulator's (several hosts split one run's robots).
  std::set<std::string> robots;
  // What the transport carries in one reset (reported in every status).
  int64_t max_reset_bytes = 0;
  // The run's key (docs/multi-host.md); empty: no key. With one, resets,
  // commands and statuses heard must be signed with it, and statuses sent are.
  std::string auth_key;
};

class SimNode {
public:
  SimNode(lcm::LCM *lcm, const SimConfig &sim, NodeConfig node);

  // Serves until stop is set; returns the process exit code.
  int run(const std::atomic<bool> &stop);

private:
  void on_reset(const lcm::ReceiveBuffer *rbuf, const std::string &channel);
  void on_command(const lcm::ReceiveBuffer *rbuf, const std::string &channel);
  void on_stray_command(const lcm::ReceiveBuffer *rbuf,
                        const std::string &channel);
  void listen_for_commands(const std::vector<std::string> &robots);
  void on_status(const lcm::ReceiveBuffer *rbuf, const std::string &channel);
  void publish(const Observation &obs);
  void publish_status(int8_t kind, int64_t episode_id,
                      std::vector<std::string> robots,
                      const std::string &reason);
  void warn(const std::string &key, const std::string &text);
  static std::string command_problem(const fgrl_msgs::velocity_command_t &msg);
  void reject_command(const std::string &robot, const std::string &reason);
  void maybe_heartbeat();
  // The bytes of a message to decode: all of them without a key; with one,
  // those a valid trailer vouches for, or false (counted, warned about).
  bool admit(const lcm::ReceiveBuffer *rbuf, const std::string &channel,
             int *size);

  lcm::LCM *lcm_;
  NodeConfig node_;
  Simulation sim_;
  int64_t decode_errors_ = 0;
  // Resets this node refused before the simulation saw them (to_spec, a
  // world spanning simulators); the status reports them with the simulation's.
  int64_t node_rejected_resets_ = 0;
  std::string reset_channel_, status_channel_;
  fgrl_msgs::laser_scan_t
      scan_msg_; // reused: publishing must not allocate every step
  fgrl_msgs::odometry_t odom_msg_;
  std::map<std::string, std::string> scan_channels_, odom_channels_;
  std::map<std::string, double> last_warning_s_;
  double next_heartbeat_s_ = 0.0;
  int64_t instance_ =
      0; // random, in every status: tells this simulator from another
  int64_t started_utime_ = 0; // [us]; of two on one prefix the older serves
  std::unique_ptr<MessageAuth> auth_; // null: no key
  std::set<int64_t> yielding_;        // later instances told to stop
  std::string
      conflict_; // why this simulator must stop: another serves its robots
  // Another instance's heartbeats: the newest one's utime.
  std::map<int64_t, int64_t> foreign_heartbeats_;
  double next_expiry_check_s_ = 0.0;
  std::map<std::string, double> last_command_rejection_s_;
  std::set<std::string>
      commanded_; // robots whose command channel is subscribed
};

// Wall-clock seconds since the Unix epoch.
double wall_seconds();

} // namespace fgrl
