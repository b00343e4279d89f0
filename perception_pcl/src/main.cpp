// perception_pcl: the objects on the table from a camera's point cloud (thesis section 6.5).
//
// Waits for the camera's pose on FRAMES (the cell's static frames), then takes <CAMERA>_POINTS
// (point_cloud_t, in base_link or the camera's depth optical frame), builds a snapshot of the
// empty workspace from the first N clouds or a saved file, then answers each cloud
// with OBJECT_CLOUDS (object_cloud_list_t): background removed, 5 mm voxels, DBSCAN clusters,
// normals towards the camera (segmentation.hpp). Packets are received on arrival and only the
// newest is kept, so a slow cloud never builds a backlog: stale ones are dropped and counted.
// Undecodable packets are counted per channel (workcell/packet_decoder.hpp), never fatal.
#include <lcm/lcm-cpp.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstring>
#include <fstream>
#include <optional>
#include <set>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "calibration.hpp"
#include "segmentation.hpp"
#include "workcell/core/arguments.hpp"
#include "workcell/core/atomic_file.hpp"
#include "workcell/frame_list_t.hpp"
#include "workcell/lcm_url.hpp"
#include "workcell/object_cloud_list_t.hpp"
#include "workcell/packet_decoder.hpp"
#include "workcell/point_cloud_t.hpp"

using namespace workcell;
using namespace workcell::perception;
using Clock = std::chrono::steady_clock;

namespace {

std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }

// A cloud of a 1280 x 1024 camera at every pixel is ~20 MB; anything beyond this is not a cloud.
constexpr std::size_t kMaxCloudBytes = 64u << 20;

struct Options {
  std::string camera = "STEREO", url = default_lcm_url();
  int snapshot_frames = 10;
  std::string background_file, save_background, region;
  SegmentationConfig segmentation;
  double max_rate = 10.0, duration = -1.0;
};

Eigen::AlignedBox3f region_of(const std::string& text) {
  const std::invalid_argument bad("--region needs six numbers X0,Y0,Z0,X1,Y1,Z1, got '" + text + "'");
  std::vector<float> v;
  std::stringstream in(text);
  for (std::string part; std::getline(in, part, ',');) {
    char* end = nullptr;
    const double x = std::strtod(part.c_str(), &end);
    if (part.empty() || *end != '\0' || !std::isfinite(x)) throw bad;
    v.push_back(static_cast<float>(x));
  }
  if (v.size() != 6) throw bad;
  return Eigen::AlignedBox3f(Eigen::Vector3f(v[0], v[1], v[2]), Eigen::Vector3f(v[3], v[4], v[5]));
}

// nullopt to go on, else the exit code (0 after --help, 2 for a refused argument).
std::optional<int> parse(int argc, char** argv, Options& o) {
  SegmentationConfig& s = o.segmentation;
  double voxel = s.voxel_size, background_distance = s.background_distance, eps = s.cluster_tolerance,
         normal_radius = s.normal_radius, no_duration = -1.0;
  Arguments args("perception_pcl",
                 "Segments the objects on the table in <CAMERA>_POINTS and publishes them on OBJECT_CLOUDS; the camera's\n"
                 "pose comes from FRAMES (sim_bridge, or python -m workcell.frames on hardware). docs/perception_pcl.md.");
  args.text("--camera", &o.camera, "the camera (default STEREO): channel NAME_POINTS, frame name_depth_optical on FRAMES");
  args.integer("--snapshot-frames", &o.snapshot_frames, 1, 100000, "the first N clouds are the empty workspace (default 10)");
  args.text("--background", &o.background_file, "load the snapshot from FILE instead (written by --save-background)");
  args.text("--save-background", &o.save_background, "take the snapshot, write it to FILE and exit");
  args.number("--voxel", &voxel, 1e-4, 1.0, "down-sampling grid, m (default 0.005)");
  args.number("--background-distance", &background_distance, 0.0, 1.0,
              "points this close to the snapshot are background, m (default 0.005)");
  args.number("--eps", &eps, 1e-4, 1.0, "DBSCAN radius, m (default 0.0125)");
  args.integer("--min-samples", &s.min_samples, 1, 1000, "DBSCAN core-point neighbours (default 4)");
  args.integer("--min-cluster-points", &s.min_cluster_points, 1, 100000000, "smallest object, voxels (default 10)");
  args.integer("--max-cluster-points", &s.max_cluster_points, 1, 100000000, "largest object, voxels (default 20000)");
  args.number("--normal-radius", &normal_radius, 1e-4, 1.0, "neighbourhood of a normal, m (default 0.015)");
  args.text("--region", &o.region, "only points in this box of base_link: X0,Y0,Z0,X1,Y1,Z1 (default -2,-2,-1,2,2,2.5)");
  args.number("--max-rate", &o.max_rate, 0.0, 1000.0, "at most this many clouds per second (default 10; 0: every cloud)");
  args.number("--duration", &no_duration, 0.0, 1e9, "stop after S seconds (default: at SIGINT/SIGTERM)");
  args.text("--lcm-url", &o.url, std::string("default $LCM_DEFAULT_URL if set, else ") + kDefaultLcmUrl);
  if (auto code = args.parse(argc, argv)) return code;
  o.duration = no_duration;
  s.voxel_size = static_cast<float>(voxel);
  s.background_distance = static_cast<float>(background_distance);
  s.cluster_tolerance = static_cast<float>(eps);
  s.normal_radius = static_cast<float>(normal_radius);
  std::string problem;
  try {
    if (!o.region.empty()) s.region = region_of(o.region);
  } catch (const std::invalid_argument& e) {
    problem = e.what();
  }
  if (problem.empty() && !o.background_file.empty() && !o.save_background.empty()) {
    problem = "--background loads a snapshot and --save-background takes one: give one of them";
  }
  if (problem.empty()) problem = check_config(s);
  if (!problem.empty()) {
    std::cerr << "perception_pcl: " << problem << "\n";
    return 2;
  }
  return std::nullopt;
}

// The multicast receive buffer a stereo cloud needs (~1.2 MB per message), as workcell.bus asks.
std::string with_receive_buffer(const std::string& url) {
  if (url.rfind("udpm://", 0) != 0 || url.find("recv_buf_size=") != std::string::npos) return url;
  return url + (url.find('?') == std::string::npos ? "?" : "&") + "recv_buf_size=4194304";
}

// ---- the snapshot file: one encoded point_cloud_t in base_link -------------------------------------

void save_background(const std::string& path, const BackgroundModel& background, int64_t utime) {
  point_cloud_t msg;
  msg.utime = utime;
  msg.seq = 0;
  msg.frame = "base_link";
  msg.num_points = background.size();
  msg.xyz.reserve(background.size());
  for (const auto& p : background.points()) msg.xyz.push_back({p.x(), p.y(), p.z()});
  msg.num_colors = 0;
  std::vector<uint8_t> bytes(msg.getEncodedSize());
  msg.encode(bytes.data(), 0, static_cast<int>(bytes.size()));
  // Whole or not at all: a snapshot cut by a kill would be refused at the next start at best.
  write_file_atomically(path, std::string(bytes.begin(), bytes.end()));
}

void load_background(const std::string& path, BackgroundModel& background) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw std::runtime_error(path + ": cannot open the background snapshot");
  const std::streamsize size = in.tellg();
  if (size <= 0 || static_cast<std::size_t>(size) > 4 * kMaxCloudBytes) {
    throw std::runtime_error(path + ": not a background snapshot (" + std::to_string(size) + " bytes)");
  }
  std::vector<char> bytes(static_cast<std::size_t>(size));
  in.seekg(0);
  in.read(bytes.data(), size);
  point_cloud_t msg;
  int used = -1;
  try {
    used = msg.decode(bytes.data(), 0, static_cast<int>(size));
  } catch (const std::exception&) {
    used = -1;
  }
  if (used != size) throw std::runtime_error(path + ": not a background snapshot (not one whole point_cloud_t; truncated or another file)");
  if (msg.frame != "base_link") throw std::runtime_error(path + ": the snapshot is in frame '" + msg.frame + "', not base_link");
  Points points;
  points.reserve(msg.xyz.size());
  for (const auto& p : msg.xyz) points.emplace_back(p[0], p[1], p[2]);
  background.add(points);
  if (background.empty()) throw std::runtime_error(path + ": the snapshot has no finite points");
}

// "p50 X p99 Y max Z" of a sample.
std::string percentiles(std::vector<double> t) {
  std::sort(t.begin(), t.end());
  const auto at = [&](double q) { return t.empty() ? 0.0 : t[std::min(t.size() - 1, static_cast<std::size_t>(q * t.size()))]; };
  std::ostringstream out;
  out.precision(3);
  out << "p50 " << at(0.5) << " p99 " << at(0.99) << " max " << (t.empty() ? 0.0 : t.back());
  return out.str();
}

// ---- the node --------------------------------------------------------------------------------------

// The newest raw packet of one channel; older unprocessed ones are overwritten and counted.
class LatestPacket {
 public:
  LatestPacket(lcm::LCM& lcm, const std::string& channel) { lcm.subscribe(channel, &LatestPacket::on_packet, this); }
  bool pending() const { return pending_; }
  int64_t received() const { return received_; }
  int64_t stale() const { return stale_; }
  // The packet as a ReceiveBuffer for PacketDecoder; valid until the next handle().
  lcm::ReceiveBuffer take() {
    pending_ = false;
    lcm::ReceiveBuffer rbuf{};
    rbuf.data = bytes_.data();
    rbuf.data_size = size_;  // beyond kMaxCloudBytes nothing was copied and the decoder refuses it
    rbuf.recv_utime = recv_utime_;
    return rbuf;
  }

 private:
  void on_packet(const lcm::ReceiveBuffer* rbuf, const std::string&) {
    ++received_;
    if (pending_) ++stale_;
    size_ = rbuf->data_size;
    const std::size_t n = size_ <= kMaxCloudBytes ? size_ : 0;  // an absurd packet is not copied
    const auto* data = static_cast<const uint8_t*>(rbuf->data);
    bytes_.assign(data, data + n);
    recv_utime_ = rbuf->recv_utime;
    pending_ = true;
  }

  std::vector<uint8_t> bytes_;
  uint32_t size_ = 0;
  int64_t recv_utime_ = 0, received_ = 0, stale_ = 0;
  bool pending_ = false;
};

class PerceptionNode {
 public:
  PerceptionNode(lcm::LCM& lcm, const Options& options, const Eigen::Isometry3d& optical_in_base)
      : lcm_(lcm),
        options_(options),
        channel_(options.camera + "_POINTS"),
        optical_frame_(depth_optical_frame(options.camera)),
        optical_in_base_(optical_in_base.cast<float>()),
        inbox_(lcm, channel_),
        background_(options.segmentation.background_distance),
        segmenter_(options.segmentation, optical_in_base.translation().cast<float>()) {}

  const std::string& channel() const { return channel_; }
  BackgroundModel& background() { return background_; }
  PacketDecoder packets{"perception_pcl"};

  // Handles LCM traffic until stop, processing the newest cloud at most max_rate times a second.
  // Returns false when stopped before a requested snapshot file was written.
  bool run(const Clock::time_point end) {
    // 10 % slack: a camera at exactly max_rate, whose clouds arrive with some jitter, loses none.
    const auto period = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(options_.max_rate > 0.0 ? 0.9 / options_.max_rate : 0.0));
    Clock::time_point next_allowed = Clock::now();
    while (!g_stop && Clock::now() < end) {
      int wait_ms = 100;
      if (inbox_.pending()) {
        const auto now = Clock::now();
        if (now >= next_allowed) {
          if (!snapshotting()) next_allowed = now + period;  // the snapshot takes every cloud
          if (!handle_cloud()) return true;  // the snapshot file is written: done
          continue;
        }
        wait_ms = static_cast<int>(std::ceil(std::chrono::duration<double, std::milli>(next_allowed - now).count()));
      }
      if (lcm_.handleTimeout(std::max(wait_ms, 1)) < 0 && !g_stop) throw std::runtime_error("LCM receive failed");
      while (lcm_.handleTimeout(0) > 0) {
      }  // drain what is queued: only the newest cloud is kept
    }
    return options_.save_background.empty();
  }

  void report(std::ostream& out) const {
    out << "perception_pcl: " << inbox_.received() << " clouds received, " << processed_ << " segmented, " << inbox_.stale()
        << " dropped as stale, " << refused_ << " refused; " << published_ << " OBJECT_CLOUDS published, " << last_objects_
        << " objects in the last; processing ms per cloud " << percentiles(times_ms_) << " (segmentation alone "
        << percentiles(segment_ms_) << ")\n";
    packets.report(out);
  }

 private:
  bool snapshotting() const { return options_.background_file.empty() && snapshots_ < options_.snapshot_frames; }

  // Returns false once the snapshot file has been written (the process then ends).
  bool handle_cloud() {
    const auto start = Clock::now();
    lcm::ReceiveBuffer rbuf = inbox_.take();
    if (!packets.decode(&rbuf, channel_, cloud_, kMaxCloudBytes)) return ++refused_, true;
    if (!to_base_link(cloud_, points_)) return ++refused_, true;

    if (snapshotting()) {
      background_.add(points_);
      if (++snapshots_ == options_.snapshot_frames) return snapshot_done();
      return true;
    }
    const auto segment_start = Clock::now();
    const SegmentationResult result = segmenter_.segment(points_, background_);
    const double segment_ms = std::chrono::duration<double, std::milli>(Clock::now() - segment_start).count();
    if (result.status != Status::kOk) {
      packets.reject(channel_, std::string("a cloud that cannot be segmented (") + status_text(result.status) + ")");
      return ++refused_, true;
    }
    ++processed_;
    publish(result);
    times_ms_.push_back(std::chrono::duration<double, std::milli>(Clock::now() - start).count());
    segment_ms_.push_back(segment_ms);
    return true;
  }

  bool snapshot_done() {
    std::cerr << "perception_pcl: background snapshot of " << snapshots_ << " clouds: " << background_.size()
              << " points\n";
    if (options_.save_background.empty()) return true;
    save_background(options_.save_background, background_, cloud_.utime);
    std::cerr << "perception_pcl: wrote the snapshot to " << options_.save_background << "\n";
    return false;
  }

  // The cloud's points in base_link; false (counted, reported once) for a frame it cannot place.
  bool to_base_link(const point_cloud_t& msg, Points& out) {
    const bool optical = msg.frame == optical_frame_;
    if (!optical && msg.frame != "base_link") {
      packets.reject(channel_, "a cloud in frame '" + msg.frame + "' (expected base_link or " + optical_frame_ + ")");
      return false;
    }
    out.resize(msg.xyz.size());
    for (std::size_t i = 0; i < msg.xyz.size(); ++i) {
      const Eigen::Vector3f p(msg.xyz[i][0], msg.xyz[i][1], msg.xyz[i][2]);
      out[i] = optical ? Eigen::Vector3f(optical_in_base_ * p) : p;
    }
    return true;
  }

  void publish(const SegmentationResult& result) {
    const std::vector<std::string> ids = tracker_.assign(result.objects);
    object_cloud_list_t msg;
    msg.utime = cloud_.utime;
    msg.seq = published_;
    msg.frame = "base_link";
    msg.cloud_seq = cloud_.seq;
    msg.num_objects = static_cast<int32_t>(result.objects.size());
    msg.objects.resize(result.objects.size());
    for (std::size_t k = 0; k < result.objects.size(); ++k) {
      const SegmentedObject& o = result.objects[k];
      segmented_object_t& m = msg.objects[k];
      m.utime = cloud_.utime;
      m.id = ids[k];
      for (int a = 0; a < 3; ++a) {
        m.centroid[a] = o.centroid[a];
        m.extent[a] = o.extent[a];
      }
      m.num_points = static_cast<int32_t>(o.points.size());
      m.xyz.resize(o.points.size());
      m.normals.resize(o.points.size());
      for (std::size_t i = 0; i < o.points.size(); ++i) {
        m.xyz[i] = {o.points[i].x(), o.points[i].y(), o.points[i].z()};
        m.normals[i] = {o.normals[i].x(), o.normals[i].y(), o.normals[i].z()};
      }
    }
    lcm_.publish("OBJECT_CLOUDS", &msg);
    ++published_;
    last_objects_ = msg.num_objects;
  }

  lcm::LCM& lcm_;
  const Options& options_;
  std::string channel_, optical_frame_;
  Eigen::Isometry3f optical_in_base_;
  LatestPacket inbox_;
  BackgroundModel background_;
  Segmenter segmenter_;
  ObjectTracker tracker_;
  point_cloud_t cloud_;
  Points points_;
  int snapshots_ = 0;
  int64_t processed_ = 0, published_ = 0, refused_ = 0, last_objects_ = 0;
  std::vector<double> times_ms_, segment_ms_;  // decode to publish; segmentation alone
};

// Handles LCM until a FRAMES list places the camera in base_link (true), or until stopped or
// `end` (false). A refused list is reported once per reason, and the wait goes on: the next
// list, a second later, may be a good one.
bool wait_for_camera(lcm::LCM& lcm, const std::string& camera, Clock::time_point end, Eigen::Isometry3d& out,
                     PacketDecoder& packets) {
  struct Waiter {
    const std::string& camera;
    PacketDecoder& packets;
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    bool found = false;
    std::set<std::string> said;
    void on_frames(const lcm::ReceiveBuffer* rbuf, const std::string& channel) {
      frame_list_t msg;
      if (found || !packets.decode(rbuf, channel, msg, 1u << 20)) return;
      std::string why;
      found = camera_in_base(msg, camera, pose, &why);
      if (!found && said.insert(why).second) {
        std::cerr << "perception_pcl: FRAMES from '" << msg.source << "' refused: " << why << "; still waiting\n";
      }
    }
  } waiter{camera, packets, Eigen::Isometry3d::Identity(), false, {}};
  // Subscribed before saying so: a launcher may start the publisher on this line.
  lcm::Subscription* sub = lcm.subscribe("FRAMES", &Waiter::on_frames, &waiter);
  std::cerr << "perception_pcl: waiting for FRAMES (" << depth_optical_frame(camera) << " in base_link)" << std::endl;
  while (!waiter.found && !g_stop && Clock::now() < end) {
    if (lcm.handleTimeout(100) < 0 && !g_stop) throw std::runtime_error("LCM receive failed");
  }
  lcm.unsubscribe(sub);
  out = waiter.pose;
  return waiter.found;
}

}  // namespace

int main(int argc, char** argv) {
  Options options;
  if (auto code = parse(argc, argv, options)) return *code;
  const std::string url = with_receive_buffer(options.url);
  lcm::LCM lcm(url);
  if (!lcm.good()) {
    std::cerr << "perception_pcl: cannot open LCM at " << url << "\n";
    return 1;
  }
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  const Clock::time_point end = options.duration >= 0.0
                                    ? Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(options.duration))
                                    : Clock::time_point::max();
  PacketDecoder frame_packets{"perception_pcl"};
  Eigen::Isometry3d optical_in_base;
  try {
    if (!wait_for_camera(lcm, options.camera, end, optical_in_base, frame_packets)) {
      std::cerr << "perception_pcl: stopped before FRAMES placed camera " << options.camera << "\n";
      frame_packets.report(std::cerr);
      return 1;
    }
  } catch (const std::exception& e) {
    std::cerr << "perception_pcl: " << e.what() << "\n";
    return 1;
  }
  PerceptionNode node(lcm, options, optical_in_base);
  if (!options.background_file.empty()) {
    try {
      load_background(options.background_file, node.background());
    } catch (const std::exception& e) {
      std::cerr << "perception_pcl: " << e.what() << "\n";
      return 1;
    }
    std::cerr << "perception_pcl: background snapshot from " << options.background_file << ": "
              << node.background().size() << " points\n";
  }
  const Eigen::Vector3d eye = optical_in_base.translation();
  std::cerr << "perception_pcl: camera " << options.camera << " at (" << eye.x() << ", " << eye.y() << ", " << eye.z()
            << ") in base_link (FRAMES); " << node.channel() << " -> OBJECT_CLOUDS on " << url << "\n";
  bool complete = true;
  try {
    complete = node.run(end);
  } catch (const std::exception& e) {
    std::cerr << "perception_pcl: " << e.what() << "\n";
    node.report(std::cerr);
    return 1;
  }
  node.report(std::cerr);
  if (!complete) {
    std::cerr << "perception_pcl: stopped before the snapshot for " << options.save_background << " was complete\n";
    return 1;
  }
  return 0;
}
