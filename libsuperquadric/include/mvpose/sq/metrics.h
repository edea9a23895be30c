// Evaluation metrics (method/superquadric.md §6): the pose distance over the
// 8 body locations (Q10) and the model vertex error between two shapes (Q11).
// Units: metres.
#pragma once

#include <array>

#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/pose.h"

namespace mvpose::sq {

// ||v_i(a) - v_i(b)|| for each location i of B, indexed by Location; of
// posed bodies or of the 8 locations themselves (e.g. a ground-truth record's).
std::array<double, kNumLocations> LocationDistances(const PosedBody& a, const PosedBody& b);
std::array<double, kNumLocations> LocationDistances(const std::array<Eigen::Vector3d, kNumLocations>& a,
                                                    const std::array<Eigen::Vector3d, kNumLocations>& b);

// (Q10) d_x = mean over the 8 locations of ||v_i(a) - v_i(b)||.
double PoseDistance(const PosedBody& a, const PosedBody& b);
double PoseDistance(const std::array<Eigen::Vector3d, kNumLocations>& a,
                    const std::array<Eigen::Vector3d, kNumLocations>& b);
double PoseDistance(const BodyShape& shape, const UpperBodyPose& a, const UpperBodyPose& b);
double PoseDistance(const BodyShape& shape, const FullBodyPose& a, const FullBodyPose& b);

// The fixed (u, v) grid of the model vertex error: SampleLinearGrid(19, 36),
// i.e. 10-degree steps in u and v, 614 vertices per part.
inline constexpr int kModelVertexGridU = 19;
inline constexpr int kModelVertexGridV = 36;

// (Q11) Mean ||zeta_v(a) - zeta_v(b)|| over the vertices of the 9 upper-body
// parts, both shapes posed in UpperBodyPose::Canonical() (root at the
// origin). Vertices correspond by index in SampleLinearGrid(num_u, num_v) of
// each part; the world position is world_from_primitive * SurfacePoint.
// Throws std::invalid_argument for an invalid shape or grid size.
double ModelVertexError(const BodyShape& a, const BodyShape& b, int num_u = kModelVertexGridU,
                        int num_v = kModelVertexGridV);

// The pose vertex error (method/results.md, Table 5.4): the same mean over
// the 9 upper-body parts' vertices with each shape in its own pose, i.e.
// shape and pose errors together. ModelVertexError is this with both in
// UpperBodyPose::Canonical(). Throws as ModelVertexError.
double PosedVertexError(const BodyShape& a, const UpperBodyPose& pose_a, const BodyShape& b,
                        const UpperBodyPose& pose_b, int num_u = kModelVertexGridU, int num_v = kModelVertexGridV);

}  // namespace mvpose::sq
