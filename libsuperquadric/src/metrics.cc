// Pose distance and model vertex error: method/superquadric.md (Q10), (Q11).
#include "mvpose/sq/metrics.h"

#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace mvpose::sq {

std::array<double, kNumLocations> LocationDistances(const std::array<Eigen::Vector3d, kNumLocations>& a,
                                                    const std::array<Eigen::Vector3d, kNumLocations>& b) {
  std::array<double, kNumLocations> d{};
  for (int i = 0; i < kNumLocations; ++i) d[i] = (a[i] - b[i]).norm();
  return d;
}

std::array<double, kNumLocations> LocationDistances(const PosedBody& a, const PosedBody& b) {
  return LocationDistances(a.locations, b.locations);
}

double PoseDistance(const std::array<Eigen::Vector3d, kNumLocations>& a,
                    const std::array<Eigen::Vector3d, kNumLocations>& b) {
  double sum = 0.0;
  for (double d : LocationDistances(a, b)) sum += d;
  return sum / kNumLocations;
}

double PoseDistance(const PosedBody& a, const PosedBody& b) { return PoseDistance(a.locations, b.locations); }

double PoseDistance(const BodyShape& shape, const UpperBodyPose& a, const UpperBodyPose& b) {
  return PoseDistance(PoseBody(shape, a), PoseBody(shape, b));
}

double PoseDistance(const BodyShape& shape, const FullBodyPose& a, const FullBodyPose& b) {
  return PoseDistance(PoseBody(shape, a), PoseBody(shape, b));
}

double PosedVertexError(const BodyShape& a, const UpperBodyPose& pose_a, const BodyShape& b,
                        const UpperBodyPose& pose_b, int num_u, int num_v) {
  std::string why;
  if (!a.IsValid(&why)) throw std::invalid_argument("PosedVertexError: invalid shape a: " + why);
  if (!b.IsValid(&why)) throw std::invalid_argument("PosedVertexError: invalid shape b: " + why);
  const SurfaceSampling grid = SampleLinearGrid(num_u, num_v);  // validates the grid size
  const PosedBody posed_a = PoseBody(a, pose_a);
  const PosedBody posed_b = PoseBody(b, pose_b);
  double sum = 0.0;
  for (int p = 0; p < kNumUpperBodyParts; ++p) {
    const Part part = static_cast<Part>(p);
    const SuperquadricParams& sa = a.OfPart(part);
    const SuperquadricParams& sb = b.OfPart(part);
    const Eigen::Isometry3d& world_from_a = posed_a.world_from_primitive[p];
    const Eigen::Isometry3d& world_from_b = posed_b.world_from_primitive[p];
    for (const Eigen::Vector2d& uv : grid.uv) {
      const Eigen::Vector3d xa = world_from_a * SurfacePoint(sa, uv.x(), uv.y());
      const Eigen::Vector3d xb = world_from_b * SurfacePoint(sb, uv.x(), uv.y());
      sum += (xa - xb).norm();
    }
  }
  return sum / (static_cast<double>(kNumUpperBodyParts) * grid.NumVertices());
}

double ModelVertexError(const BodyShape& a, const BodyShape& b, int num_u, int num_v) {
  const UpperBodyPose canonical = UpperBodyPose::Canonical();
  return PosedVertexError(a, canonical, b, canonical, num_u, num_v);
}

}  // namespace mvpose::sq
