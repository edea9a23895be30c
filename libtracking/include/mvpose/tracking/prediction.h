// Predictions for the next frame from the K best trajectories,
// method/tracking.md §4:
//  1. draw N trajectories with replacement, P(k) ∝ exp(δ_k - max δ);
//  2. per drawn trajectory, a constant-acceleration Kalman filter
//     (kalman.h) per location over the trajectory's location positions;
//  3. l_j ~ N(H z-, H P- H^T) independently per location;
//  4. inverse kinematics (T12) from the trajectory's last pose to the
//     sampled locations: tracking::FitPose, Levenberg-Marquardt over the 16
//     free upper-body parameters (theta_h fixed), location targets weight 1,
//     the weak angle prior toward the start pose of IkOptions, result
//     canonicalised (sq::UpperBodyPose::Canonicalize: angles wrapped,
//     theta of 3-DOF joints in [0, pi]). There are no box constraints (the
//     method does not give the joint limits, open point 9); a caller that
//     needs them rejects or clamps the result. The legs keep the start pose.
//     psi_h (the head's turn about its own axis) moves none of the 8
//     locations; it keeps the start pose's value (through the prior).
// The filter runs once per distinct drawn trajectory; the samples differ.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"
#include "mvpose/tracking/inverse_kinematics.h"
#include "mvpose/tracking/kalman.h"
#include "mvpose/tracking/transition_model.h"

namespace mvpose::tracking {

// One of the K best trajectories as the predictor needs it.
struct TrajectoryTrack {
  double score = 0;                      // δ_k (list_viterbi.h Trajectory::score)
  std::vector<LocationArray> locations;  // the 8 locations per frame, oldest first (>= 1 frame)
  sq::UpperBodyPose last_pose;           // the state's pose at the last frame
};

struct PredictionOptions {
  int num_predictions = 400;  // N_pred
  KalmanOptions kalman;
  // Add R to the sampling covariance (open point 8; default no).
  bool include_measurement_noise = false;
  // false: use the predicted mean locations (no sampling; for tests).
  bool sample_locations = true;
  IkOptions ik;  // upper_body_only is forced on
  bool parallel = true;  // TBB over predictions

  bool IsValid(std::string* why = nullptr) const;
};

struct Prediction {
  sq::UpperBodyPose pose;
  int trajectory = 0;            // index into the input trajectories
  LocationArray target;          // the sampled locations
  double location_rms = 0;       // RMS distance (m) of the fitted locations to `target`
};

struct PredictionReport {
  int distinct_trajectories = 0;  // how many different trajectories were drawn
  double max_score = 0;
};

// Draws n indices with replacement ∝ exp(scores - max). Deterministic for a seed.
std::vector<int> SampleTrajectories(std::span<const double> scores, int n, std::uint64_t seed);

// Predictions for the next frame. Deterministic for equal inputs and seed
// (independent of threading). std::invalid_argument for no trajectories,
// a trajectory without locations, non-finite input or invalid options.
std::vector<Prediction> PredictPoses(const sq::BodyShape& shape, std::span<const TrajectoryTrack> trajectories,
                                     const PredictionOptions& options, std::uint64_t seed,
                                     PredictionReport* report = nullptr);

}  // namespace mvpose::tracking
