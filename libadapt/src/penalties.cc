#include "mvpose/adapt/penalties.h"

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace mvpose::adapt {
namespace {

namespace pi = sq::pose_index;

double Deg(double degrees) { return degrees * std::numbers::pi / 180.0; }

template <int N>
double PenaltyImpl(const PoseBounds& bounds, const Eigen::Matrix<double, N, 1>& x,
                   Eigen::Matrix<double, N, 1>* gradient) {
  std::string why;
  if (!bounds.IsValid(&why)) throw std::invalid_argument("PosePenalty: bounds: " + why);
  if (gradient != nullptr) gradient->setZero();
  double energy = 0;
  for (int i = 0; i < N; ++i) {
    if (!bounds.bounded[i]) continue;
    const double l = bounds.lower[i];
    const double u = bounds.upper[i];
    const double width = u - l;
    // method/mvpose.md (M8), method/adapt.md (S10).
    double excess = 0;
    if (x[i] > u) excess = x[i] - u;
    if (x[i] < l) excess = x[i] - l;  // signed: negative below the box
    energy += (excess / width) * (excess / width);
    if (gradient != nullptr) (*gradient)[i] = 2 * excess / (width * width);
  }
  return energy;
}

}  // namespace

PoseBounds PoseBounds::TableA1() {
  PoseBounds b;
  auto set = [&b](int i, double lo_deg, double hi_deg) {
    b.lower[i] = Deg(lo_deg);
    b.upper[i] = Deg(hi_deg);
    b.bounded[i] = true;
  };
  set(pi::kTorsoPhi, 75, 90);
  set(pi::kTorsoTheta, 80, 100);
  set(pi::kHeadPhi, -30, 0);
  set(pi::kHeadPsi, -30, 30);
  for (int base : {pi::kLeftShoulderPhi, pi::kRightShoulderPhi}) {
    set(base + 0, -45, 144);
    set(base + 1, 15, 148);
    set(base + 2, -80, 100);
  }
  set(pi::kLeftElbow, 0, 140);
  set(pi::kRightElbow, 0, 140);
  return b;
}

bool PoseBounds::IsValid(std::string* why) const {
  for (int i = 0; i < sq::kFullBodyPoseDim; ++i) {
    if (!bounded[i]) continue;
    if (!std::isfinite(lower[i]) || !std::isfinite(upper[i]) || !(lower[i] < upper[i])) {
      if (why != nullptr) {
        *why = "entry " + std::to_string(i) + ": expected finite lower < upper, got [" +
               std::to_string(lower[i]) + ", " + std::to_string(upper[i]) + "]";
      }
      return false;
    }
  }
  return true;
}

double PosePenalty(const PoseBounds& bounds, const sq::FullBodyPose& pose,
                   Eigen::Matrix<double, sq::kFullBodyPoseDim, 1>* gradient) {
  return PenaltyImpl<sq::kFullBodyPoseDim>(bounds, pose.vector(), gradient);
}

double PosePenalty(const PoseBounds& bounds, const sq::UpperBodyPose& pose,
                   Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>* gradient) {
  return PenaltyImpl<sq::kUpperBodyPoseDim>(bounds, pose.vector(), gradient);
}

}  // namespace mvpose::adapt
