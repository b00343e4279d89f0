// The segmentation pipeline of segmentation.hpp; the only translation unit that includes PCL.
#include "segmentation.hpp"

#include <pcl/features/normal_3d.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <numeric>
#include <sstream>

namespace workcell::perception {

namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

// Grid coordinates packed into one key: 21 bits per axis, so +-2^20 cells.
constexpr std::int64_t kHalfRange = 1 << 20;

bool cell_of(const Eigen::Vector3f& p, float size, Eigen::Vector3i& cell) {
  const Eigen::Vector3f scaled = (p / size).array().floor();
  if ((scaled.array().abs() >= static_cast<float>(kHalfRange - 2)).any()) return false;
  cell = scaled.cast<int>();
  return true;
}

std::uint64_t key_of(const Eigen::Vector3i& c) {
  const auto part = [](int v) { return static_cast<std::uint64_t>(v + kHalfRange) & 0x1fffffu; };
  return (part(c.x()) << 42) | (part(c.y()) << 21) | part(c.z());
}

bool finite(const Eigen::Vector3f& p) { return p.allFinite(); }

}  // namespace

// ---- configuration and status -------------------------------------------------------------------

std::string check_config(const SegmentationConfig& c) {
  std::ostringstream why;
  const auto in = [](float v, float lo, float hi) { return std::isfinite(v) && v >= lo && v <= hi; };
  if (!in(c.voxel_size, 0.0005f, 0.1f)) why << "voxel_size must be in [0.0005, 0.1] m";
  else if (!in(c.background_distance, 1e-4f, 0.1f)) why << "background_distance must be in [0.0001, 0.1] m";
  else if (!in(c.cluster_tolerance, 1e-4f, 0.5f)) why << "cluster_tolerance must be in [0.0001, 0.5] m";
  else if (c.min_samples < 1) why << "min_samples must be >= 1";
  else if (c.min_cluster_points < 1) why << "min_cluster_points must be >= 1";
  else if (c.max_cluster_points < c.min_cluster_points) why << "max_cluster_points must be >= min_cluster_points";
  else if (c.max_objects < 1 || c.max_objects > 1000) why << "max_objects must be in [1, 1000]";
  else if (!in(c.normal_radius, 1e-4f, 0.5f)) why << "normal_radius must be in [0.0001, 0.5] m";
  else if (c.max_input_points < 1) why << "max_input_points must be >= 1";
  else if (!c.region.min().allFinite() || !c.region.max().allFinite() || c.region.isEmpty()) {
    why << "region must be a finite box with min < max";
  } else {
    // pcl::VoxelGrid refuses (and passes the cloud through unfiltered) beyond INT_MAX voxels.
    const Eigen::Array3d cells = (c.region.sizes().cast<double>() / c.voxel_size).array().ceil() + 1.0;
    if (cells.prod() >= static_cast<double>(INT_MAX)) {
      why << "region is too large for voxel_size (" << cells.prod() << " voxels, the grid holds " << INT_MAX << ")";
    }
  }
  return why.str();
}

const char* status_text(Status status) {
  switch (status) {
    case Status::kOk: return "ok";
    case Status::kEmptyCloud: return "the cloud has no points";
    case Status::kNoFinitePoints: return "the cloud has no finite points";
    case Status::kNoBackground: return "no snapshot of the empty workspace";
    case Status::kBadConfig: return "the segmentation configuration is invalid";
  }
  return "unknown status";
}

// ---- the background snapshot --------------------------------------------------------------------

BackgroundModel::BackgroundModel(float distance, float storage_voxel, int max_points)
    : distance_(distance), storage_voxel_(storage_voxel), max_points_(max_points) {}

int BackgroundModel::add(const Points& cloud) {
  int added = 0;
  Eigen::Vector3i fine, cell;
  for (const Eigen::Vector3f& p : cloud) {
    if (size() >= max_points_) break;
    if (!finite(p) || !cell_of(p, storage_voxel_, fine) || !cell_of(p, 2.0f * distance_, cell)) continue;
    if (!stored_.emplace(key_of(fine), 0).second) continue;  // this storage voxel has its point
    points_.push_back(p);
    ++added;
  }
  if (added > 0) index();
  return added;
}

void BackgroundModel::index() {
  const float cell_size = 2.0f * distance_;
  std::vector<std::pair<std::uint64_t, int>> keyed(points_.size());
  Eigen::Vector3i cell;
  for (int i = 0; i < size(); ++i) {
    cell_of(points_[i], cell_size, cell);  // in range: add() checked it
    keyed[i] = {key_of(cell), i};
  }
  std::sort(keyed.begin(), keyed.end());
  Points sorted(points_.size());
  cells_.clear();
  for (int i = 0; i < size(); ++i) {
    sorted[i] = points_[keyed[i].second];
    auto [it, fresh] = cells_.emplace(keyed[i].first, std::make_pair(i, i + 1));
    if (!fresh) it->second.second = i + 1;
  }
  points_ = std::move(sorted);
}

bool BackgroundModel::contains(const Eigen::Vector3f& p) const {
  const float cell_size = 2.0f * distance_;
  Eigen::Vector3i centre;
  if (!finite(p) || !cell_of(p, cell_size, centre)) return false;
  // The neighbour on the near side of each axis: p is within distance_ of that face only.
  const Eigen::Vector3f within = p / cell_size - centre.cast<float>();
  const Eigen::Vector3i side((within.array() < 0.5f).select(Eigen::Vector3i::Constant(-1), Eigen::Vector3i::Constant(1)));
  const float d2 = distance_ * distance_;
  for (int corner = 0; corner < 8; ++corner) {  // corner 0 is p's own cell: the usual answer
    const Eigen::Vector3i c = centre + Eigen::Vector3i(corner & 1 ? side.x() : 0, corner & 2 ? side.y() : 0, corner & 4 ? side.z() : 0);
    const auto it = cells_.find(key_of(c));
    if (it == cells_.end()) continue;
    for (int i = it->second.first; i < it->second.second; ++i) {
      if ((points_[i] - p).squaredNorm() <= d2) return true;
    }
  }
  return false;
}

// ---- the pipeline ---------------------------------------------------------------------------------

namespace {

// Finite points inside the region, not in the snapshot, thinned evenly to the input bound.
Cloud::Ptr foreground_of(const Points& cloud, const BackgroundModel& background, const SegmentationConfig& config,
                         SegmentationStats& stats) {
  const std::size_t stride = (cloud.size() + config.max_input_points - 1) / config.max_input_points;
  Cloud::Ptr out(new Cloud);
  out->reserve(std::min<std::size_t>(cloud.size(), config.max_input_points));
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    const Eigen::Vector3f& p = cloud[i];
    if (!finite(p)) {
      ++stats.non_finite;
    } else if (stride > 1 && i % stride != 0) {
      ++stats.thinned;
    } else if (!config.region.contains(p)) {
      ++stats.outside_region;
    } else if (background.contains(p)) {
      ++stats.background;
    } else {
      out->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    }
  }
  stats.foreground = static_cast<int>(out->size());
  return out;
}

Cloud::Ptr downsample(const Cloud::Ptr& cloud, float voxel) {
  Cloud::Ptr out(new Cloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(cloud);
  grid.setLeafSize(voxel, voxel, voxel);
  grid.filter(*out);
  return out;
}

// DBSCAN (Ester et al. 1996, the thesis's [35]) with PCL's parts: core points have at least
// min_samples neighbours within eps (the point included, as scikit-learn counts); core points
// within eps of each other form one cluster, which is pcl::EuclideanClusterExtraction run on the
// core points alone; each other point joins the cluster of its nearest core point within eps, or
// is noise. Returns a label per point, -1 for noise.
std::vector<int> dbscan(const Cloud::Ptr& cloud, float eps, int min_samples) {
  const int n = static_cast<int>(cloud->size());
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  tree->setInputCloud(cloud);
  std::vector<pcl::Indices> neighbours(n);
  std::vector<std::vector<float>> distances(n);
  pcl::IndicesPtr core(new pcl::Indices);
  std::vector<bool> is_core(n, false);
  for (int i = 0; i < n; ++i) {
    tree->radiusSearch((*cloud)[i], eps, neighbours[i], distances[i]);
    if (static_cast<int>(neighbours[i].size()) >= min_samples) {
      is_core[i] = true;
      core->push_back(i);
    }
  }
  std::vector<int> label(n, -1);
  if (core->empty()) return label;

  std::vector<pcl::PointIndices> clusters;
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> extraction;
  extraction.setInputCloud(cloud);
  extraction.setIndices(core);
  extraction.setClusterTolerance(eps);
  extraction.setMinClusterSize(1);
  extraction.setMaxClusterSize(std::numeric_limits<int>::max());
  extraction.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
  extraction.extract(clusters);
  for (std::size_t c = 0; c < clusters.size(); ++c) {
    for (const auto i : clusters[c].indices) label[i] = static_cast<int>(c);
  }
  for (int i = 0; i < n; ++i) {
    if (is_core[i]) continue;
    float best = std::numeric_limits<float>::infinity();
    for (std::size_t k = 0; k < neighbours[i].size(); ++k) {
      const int j = neighbours[i][k];
      if (is_core[j] && distances[i][k] < best) {
        best = distances[i][k];
        label[i] = label[j];
      }
    }
  }
  return label;
}

// Normals fitted over normal_radius and turned towards the viewpoint; a point with too few
// neighbours for a plane gets the unit direction to the viewpoint.
void add_normals(const Cloud::Ptr& cluster, const Eigen::Vector3f& viewpoint, float radius, SegmentedObject& object,
                 int& fallbacks) {
  pcl::PointCloud<pcl::Normal> normals;
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> estimation;
  estimation.setInputCloud(cluster);
  estimation.setSearchMethod(pcl::search::KdTree<pcl::PointXYZ>::Ptr(new pcl::search::KdTree<pcl::PointXYZ>));
  estimation.setRadiusSearch(radius);
  estimation.setViewPoint(viewpoint.x(), viewpoint.y(), viewpoint.z());
  estimation.compute(normals);
  object.normals.resize(cluster->size());
  for (std::size_t i = 0; i < cluster->size(); ++i) {
    Eigen::Vector3f n = normals[i].getNormalVector3fMap();
    if (!n.allFinite() || n.norm() < 0.5f) {
      const Eigen::Vector3f towards = viewpoint - object.points[i];
      n = towards.norm() > 0.0f ? Eigen::Vector3f(towards.normalized()) : Eigen::Vector3f::UnitZ();
      ++fallbacks;
    }
    object.normals[i] = n.normalized();
  }
}

SegmentedObject make_object(const Cloud& cloud, const std::vector<int>& members) {
  SegmentedObject object;
  object.points.reserve(members.size());
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity());
  Eigen::Vector3f hi = -lo;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();  // double: thousands of points summed
  for (int i : members) {
    const Eigen::Vector3f p = cloud[i].getVector3fMap();
    object.points.push_back(p);
    sum += p.cast<double>();
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  object.centroid = (sum / static_cast<double>(members.size())).cast<float>();
  object.extent = hi - lo;
  return object;
}

}  // namespace

Segmenter::Segmenter(SegmentationConfig config, Eigen::Vector3f viewpoint) : config_(config), viewpoint_(viewpoint) {}

SegmentationResult Segmenter::segment(const Points& cloud, const BackgroundModel& background) const {
  SegmentationResult result;
  SegmentationStats& stats = result.stats;
  stats.input_points = static_cast<int>(cloud.size());
  if (!check_config(config_).empty()) return result.status = Status::kBadConfig, result;
  if (cloud.empty()) return result.status = Status::kEmptyCloud, result;
  if (background.empty()) return result.status = Status::kNoBackground, result;

  const Cloud::Ptr foreground = foreground_of(cloud, background, config_, stats);
  if (stats.non_finite == stats.input_points) return result.status = Status::kNoFinitePoints, result;
  if (foreground->empty()) return result;  // nothing on the table

  const Cloud::Ptr down = downsample(foreground, config_.voxel_size);
  stats.downsampled = static_cast<int>(down->size());
  const std::vector<int> label = dbscan(down, config_.cluster_tolerance, config_.min_samples);

  const int clusters = label.empty() ? 0 : *std::max_element(label.begin(), label.end()) + 1;
  std::vector<std::vector<int>> members(clusters);
  for (int i = 0; i < static_cast<int>(label.size()); ++i) {
    if (label[i] >= 0) members[label[i]].push_back(i);
  }
  // Largest first; equal sizes by their first point, so the order is reproducible.
  std::vector<int> order(clusters);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    return members[a].size() != members[b].size() ? members[a].size() > members[b].size() : members[a][0] < members[b][0];
  });
  stats.noise = static_cast<int>(std::count(label.begin(), label.end(), -1));
  for (int c : order) {
    const int size = static_cast<int>(members[c].size());
    if (size < config_.min_cluster_points) {
      stats.noise += size;
      continue;
    }
    if (size > config_.max_cluster_points) {
      ++stats.clusters_too_large;
      continue;
    }
    if (static_cast<int>(result.objects.size()) >= config_.max_objects) {
      ++stats.clusters_over_limit;
      continue;
    }
    SegmentedObject object = make_object(*down, members[c]);
    Cloud::Ptr points(new Cloud);
    for (const auto& p : object.points) points->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    add_normals(points, viewpoint_, config_.normal_radius, object, stats.normals_fallback);
    result.objects.push_back(std::move(object));
  }
  return result;
}

// ---- stable ids -----------------------------------------------------------------------------------

std::vector<std::string> ObjectTracker::assign(const std::vector<SegmentedObject>& objects) {
  // Greedy by distance over every (object, track) pair within reach: the closest pairs first.
  struct Pair {
    float distance;
    int object, track;
  };
  std::vector<Pair> pairs;
  for (int o = 0; o < static_cast<int>(objects.size()); ++o) {
    for (int t = 0; t < static_cast<int>(tracks_.size()); ++t) {
      const float d = (objects[o].centroid - tracks_[t].centroid).norm();
      if (d <= match_distance_) pairs.push_back({d, o, t});
    }
  }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) { return a.distance < b.distance; });
  std::vector<std::string> ids(objects.size());
  std::vector<bool> track_used(tracks_.size(), false);
  for (const Pair& p : pairs) {
    if (!ids[p.object].empty() || track_used[p.track]) continue;
    ids[p.object] = tracks_[p.track].id;
    track_used[p.track] = true;
  }
  std::vector<Track> next;
  for (int o = 0; o < static_cast<int>(objects.size()); ++o) {
    if (ids[o].empty()) ids[o] = "object_" + std::to_string(next_id_++);
    next.push_back({ids[o], objects[o].centroid, 0});
  }
  for (std::size_t t = 0; t < tracks_.size(); ++t) {
    if (!track_used[t] && tracks_[t].missed < max_missed_) next.push_back({tracks_[t].id, tracks_[t].centroid, tracks_[t].missed + 1});
  }
  tracks_ = std::move(next);
  return ids;
}

}  // namespace workcell::perception
