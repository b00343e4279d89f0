// Object segmentation of a point cloud (thesis section 6.5, Fig. 6.4), transport-free: background
// removal against a snapshot of the empty workspace, 5 mm voxel-grid down-sampling, DBSCAN-style
// clustering, normals oriented towards the camera, and per-object centroid and extent.
//
// The interface is plain Eigen and std types so that callers (the LCM process, the tests) do not
// compile PCL's headers; PCL lives in segmentation.cpp only. Everything is in one frame, normally
// base_link. Nothing here throws on bad data: a cloud that cannot be used gives a Status.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

namespace workcell::perception {

using Points = std::vector<Eigen::Vector3f>;

struct SegmentationConfig {
  // Down-sampling grid (thesis: "a voxel grid filter with step size 5mm").
  float voxel_size = 0.005f;
  // A point closer than this to a point of the empty-workspace snapshot is background. A few
  // sigma of the depth noise: the stereo camera's ~0.6 mm at 1 m; the Kinect needs more.
  float background_distance = 0.005f;
  // DBSCAN: eps, the neighbourhood radius, and min_samples, the neighbours (the point included)
  // that make a point a core point; clusters smaller than min_cluster_points are noise.
  float cluster_tolerance = 0.0125f;
  int min_samples = 4;
  int min_cluster_points = 10;
  // Larger clusters are not objects on the table (an arm that moved since the snapshot).
  int max_cluster_points = 20000;
  int max_objects = 32;
  // Radius of the neighbourhood a normal is fitted to (pcl::NormalEstimation).
  float normal_radius = 0.015f;
  // The work per cloud is bounded: beyond this many points the cloud is thinned evenly first.
  int max_input_points = 1 << 20;
  // Points outside this box are ignored: the region of interest (thesis Fig. 6.4b). It also keeps
  // the voxel grid's integer indices in range.
  Eigen::AlignedBox3f region{Eigen::Vector3f(-2.0f, -2.0f, -1.0f), Eigen::Vector3f(2.0f, 2.0f, 2.5f)};
};

// "" when the configuration is usable, else what is wrong with it (names the field).
std::string check_config(const SegmentationConfig& config);

enum class Status {
  kOk,              // objects (possibly none: nothing is on the table)
  kEmptyCloud,      // the cloud has no points
  kNoFinitePoints,  // every point is NaN or infinite
  kNoBackground,    // no snapshot of the empty workspace yet
  kBadConfig,       // check_config() refused the configuration
};
const char* status_text(Status status);

struct SegmentedObject {
  Points points;   // down-sampled, in the cloud's frame
  Points normals;  // unit, towards the viewpoint, one per point
  Eigen::Vector3f centroid = Eigen::Vector3f::Zero();  // mean of the points
  Eigen::Vector3f extent = Eigen::Vector3f::Zero();    // max - min per axis
};

// What happened to the points of one cloud, for logs and tests.
struct SegmentationStats {
  int input_points = 0;
  int non_finite = 0;          // NaN / infinite points dropped
  int thinned = 0;             // dropped to stay within max_input_points
  int outside_region = 0;
  int background = 0;          // removed as part of the snapshot
  int foreground = 0;          // what was left for down-sampling
  int downsampled = 0;         // voxels after the grid
  int noise = 0;               // down-sampled points in no cluster
  int clusters_too_large = 0;  // clusters dropped by max_cluster_points
  int clusters_over_limit = 0; // clusters dropped by max_objects
  int normals_fallback = 0;    // points without enough neighbours for a fit: normal = towards the viewpoint
};

struct SegmentationResult {
  Status status = Status::kOk;
  std::vector<SegmentedObject> objects;  // largest first
  SegmentationStats stats;
};

// The snapshot of the empty workspace: its points, kept on a fine grid (one per storage voxel, so
// that many frames of the same table do not grow it), sorted into cells of twice the background
// distance. A point within the distance of a snapshot point has it in its own cell or in one of the
// seven neighbours on the point's side of each axis, so the test is exact in eight cell lookups.
class BackgroundModel {
 public:
  // distance: the background distance; storage_voxel: the grid the snapshot is kept on.
  explicit BackgroundModel(float distance = 0.005f, float storage_voxel = 0.002f, int max_points = 4 << 20);

  // Adds a cloud of the empty workspace; non-finite points are skipped. Returns the points added.
  int add(const Points& cloud);
  bool empty() const { return points_.empty(); }
  int size() const { return static_cast<int>(points_.size()); }
  float distance() const { return distance_; }
  const Points& points() const { return points_; }
  // True when a snapshot point lies within distance() of p.
  bool contains(const Eigen::Vector3f& p) const;

 private:
  void index();  // sorts points_ by cell and rebuilds cells_

  float distance_, storage_voxel_;
  int max_points_;
  Points points_;
  std::unordered_map<std::uint64_t, char> stored_;                          // storage voxels in use
  std::unordered_map<std::uint64_t, std::pair<int, int>> cells_;  // cell -> [begin, end) of points_
};

// One cloud -> its objects. Holds only the configuration and the viewpoint (the camera origin).
class Segmenter {
 public:
  Segmenter(SegmentationConfig config, Eigen::Vector3f viewpoint);
  const SegmentationConfig& config() const { return config_; }
  SegmentationResult segment(const Points& cloud, const BackgroundModel& background) const;

 private:
  SegmentationConfig config_;
  Eigen::Vector3f viewpoint_;
};

// Stable ids ("object_3") across clouds: an object keeps the id of the track nearest to its
// centroid within match_distance; new objects get the next number. A track missed in a cloud
// (an object hidden for a frame) is kept for max_missed clouds.
class ObjectTracker {
 public:
  explicit ObjectTracker(float match_distance = 0.02f, int max_missed = 10)
      : match_distance_(match_distance), max_missed_(max_missed) {}
  std::vector<std::string> assign(const std::vector<SegmentedObject>& objects);

 private:
  struct Track {
    std::string id;
    Eigen::Vector3f centroid;
    int missed = 0;
  };
  float match_distance_;
  int max_missed_;
  int next_id_ = 1;
  std::vector<Track> tracks_;
};

}  // namespace workcell::perception
