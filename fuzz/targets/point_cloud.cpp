// perception_pcl's handling of a POINT_CLOUD packet, transport-free: the cloud's points segmented
// against a snapshot of an empty table (Segmenter, the process's configuration), the objects
// tracked (ObjectTracker), and the cloud itself taken as a snapshot (BackgroundModel::add). The
// input is the packet; perception_pcl refuses one that does not decode before any of this.
// (Placing a cloud from the camera's optical frame is main.cpp's, a rotation; the FRAMES lists
// it is placed by are the target frame_list.)
#include <cstdint>

#include "segmentation.hpp"
#include "workcell/point_cloud_t.hpp"

namespace {

using namespace workcell;
using namespace workcell::perception;

const BackgroundModel& table() {
  static const BackgroundModel background = [] {
    BackgroundModel b;
    Points plane;
    for (int i = -50; i <= 50; ++i)
      for (int j = -50; j <= 50; ++j) plane.emplace_back(0.01f * i + 0.5f, 0.01f * j, 0.0f);
    b.add(plane);
    return b;
  }();
  return background;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (64u << 20)) return -1;
  point_cloud_t msg;
  if (msg.decode(data, 0, static_cast<int>(size)) != static_cast<int>(size)) return 0;
  Points points(msg.xyz.size());
  for (size_t i = 0; i < msg.xyz.size(); ++i) points[i] = Eigen::Vector3f(msg.xyz[i][0], msg.xyz[i][1], msg.xyz[i][2]);

  static const Segmenter segmenter(SegmentationConfig{}, Eigen::Vector3f(0.5f, 0.0f, 1.2f));
  const SegmentationResult result = segmenter.segment(points, table());
  ObjectTracker tracker;
  tracker.assign(result.objects);

  BackgroundModel snapshot;
  snapshot.add(points);
  return 0;
}
