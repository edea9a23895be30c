// The sequence tracker (method/tracking.md §1-4): the HMM whose states at
// frame t are that frame's verified hypotheses (detections) plus the
// verified predictions made at t-1, decoded by the parallel List Viterbi
// algorithm (tracking/list_viterbi.h) into the K_traj best trajectories
// over a sliding window, and the predictions for the next frame
// (tracking/prediction.h) sampled from those trajectories.
//
// Per frame t the caller:
//   1. runs the cascade (detections, ranked best first);
//   2. verifies the poses returned by the previous Predict() like
//      detections (rendering stage: log_likelihood / log_render filled);
//   3. calls AddFrame(t, detections, predictions) and reads the output;
//   4. calls Predict() for frame t+1.
//
// Scores (T3'): J = sum_t e(s_t) + lambda * sum_t log p(s_t | s_{t-1}) with
// the emission e = log_likelihood (M5) by default or log_render (M4)
// (tracking.md open point 1), plus log_cues (the rendering verifier's
// extra cues, e.g. texture: the combined score of method/adapt.md), and
// the transition from the TransitionModel (T4) on the states' 8 locations,
// with its walking-direction term weighted by heading_weight. The start
// state has a uniform prior.
//
// Decoding (tracking.md open point 5): the List Viterbi runs incrementally
// from the first frame; back-pointers, and the states they point to, are
// kept for the last `window` frames only, so memory is bounded by
// window x |S_t| states and window x |S_t| x K back-pointers (about 120 MB
// for 50 x 1200 x 500).
//
// Restarts: a frame with no states (no person), a frame whose states all
// have an emission of -infinity, a gap in the frame numbers (the motion
// prior is per frame) and Reset() end the current trajectories; the next
// frame starts new ones from the uniform prior (T5), and Predict() returns
// nothing until then.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "mvpose/cascade.h"
#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"
#include "mvpose/tracking/list_viterbi.h"
#include "mvpose/tracking/prediction.h"
#include "mvpose/tracking/transition_model.h"

namespace mvpose {

struct TrackerOptions {
  int trajectories = 500;      // K_traj (1..4096)
  int window = 50;             // T (frames kept for back-tracking, >= 1)
  double lambda = 0.28;        // transition weight (>= 0)
  int delay = 10;              // delayed final decision (frames, 0..window-1)
  int states_per_frame = 800;  // K_PosVerRdr detections entering the trellis (best first)
  int predictions = 400;       // N_pred = K_PosVerRdr / 2 for the next frame (0 = no predictions)
  std::uint32_t seed = 1;
  // Weight of the motion model's walking-direction term (transition_model.h)
  // inside the transition; 0 = (T4) alone, as in the method (the default:
  // on held-out scenes the term helped where people walk and hurt where
  // they stand, docs/tracking.md). Ignored for a model without the term.
  double heading_weight = 0.0;
  // Facing the motion (an extension, 0 = off): while the best trajectory's
  // torso centre (the same for a state and its front/back-turned twin)
  // moved at least facing_min_speed metres per frame over its last
  // facing_frames frames, every new state's emission gains
  // facing_weight * (log p(alpha | speed) + log pi), alpha the angle
  // between that motion and the state's front, p the walking-direction
  // density of the motion model (0 for a model without it). Unlike
  // heading_weight it measures the motion over many frames, not the
  // frame-to-frame jitter.
  double facing_weight = 0.0;
  int facing_frames = 10;
  double facing_min_speed = 0.02;
  // The HMM emission (method/tracking.md open point 1): (M4), the
  // posterior of the rendering classes, by default, or (M5), the target
  // likelihood the method's text names. (M5)'s target density is narrow
  // and penalises fits better than the training targets'; on held-out
  // scenes (M4) gave 25.2 against 33.2 cm (docs/tracking.md §7).
  enum class Emission { kLikelihood, kProbability } emission = Emission::kProbability;
  // Kalman noise, sampling and inverse kinematics of the predictions
  // (tracking/prediction.h); its num_predictions is ignored (`predictions`
  // counts).
  tracking::PredictionOptions prediction;

  bool IsValid(std::string* why = nullptr) const;
};

struct TrackerOutput {
  int frame = 0;
  bool has_pose = false;  // false for an empty frame or one without a finite path
  // The rank-1 trajectory's state at this frame (immediate output).
  Hypothesis current;
  // The current states of the K best trajectories, best first, each state
  // once (at the rank of its best trajectory); ranked[0] is `current`.
  std::vector<Hypothesis> ranked;
  // (frame t - delay, the rank-1 trajectory's state there) once the
  // current trajectories reach back that far.
  std::optional<std::pair<int, Hypothesis>> delayed;
};

// In the output hypotheses, log_score is the score J of the trajectory
// the state was read from; every other field is the caller's.
class SequenceTracker {
 public:
  // std::invalid_argument for invalid options, an invalid shape or an
  // empty transition model. The shape and the model are copied.
  SequenceTracker(const sq::BodyShape& shape, TrackerOptions options = {},
                  const tracking::TransitionModel& model = tracking::DefaultTransitionModel());

  // Frame t's states: the detections (in the caller's ranking, best first;
  // the first states_per_frame are kept) and the verified predictions made
  // at t-1 (all kept). Hypotheses whose 8 locations are all zero (not
  // filled) get them from their pose (FillLocations). Frames must increase
  // (std::invalid_argument otherwise); a gap restarts the trajectories.
  // std::invalid_argument for a NaN or +infinity emission or non-finite
  // locations, naming the state.
  TrackerOutput AddFrame(int frame, std::vector<Hypothesis> detections, std::vector<Hypothesis> predictions);
  // The same with one list: hypotheses with source_view >= 0 are
  // detections, the others (source_view = -1, as for a prediction, and the
  // default of Hypothesis) predictions; the relative order is kept.
  TrackerOutput AddFrame(int frame, std::vector<Hypothesis> states);

  // Predictions for frame t+1 (tracking.md §4): N_pred trajectories drawn
  // with replacement from the K best, P ∝ exp(J), a Kalman filter per
  // location over each drawn trajectory (its frames in the window), the
  // locations sampled from the prediction, and inverse kinematics from the
  // trajectory's last pose (tracking::PredictPoses). Deterministic for the
  // seed and frame. Empty before the first frame, after a restart, or with
  // predictions = 0. The caller verifies them and passes them with the
  // next frame's detections.
  std::vector<sq::UpperBodyPose> Predict();

  // Ends the current trajectories (a frame with no person): the trellis
  // restarts at the next AddFrame, which may have any frame number.
  void Reset();

  // The body shape of the states added from now on and of the predictions
  // (on-line shape adaptation); the stored states keep their locations.
  // std::invalid_argument for an invalid shape.
  void SetShape(const sq::BodyShape& shape);

  // The rank-1 trajectory over the window, oldest first, as (frame, state):
  // the final back-tracked path (at the end of a sequence, it gives the
  // delayed decision of the last `delay` frames). Empty if there is none.
  std::vector<std::pair<int, Hypothesis>> BestPath() const;
  // The horizontal displacement of the best trajectory's torso centre over
  // its last `steps` frames (the same for a state and its front/back-turned
  // twin), or nullopt when the trajectory is shorter.
  std::optional<Eigen::Vector3d> BestMotion(int steps) const;

  // Frames of the current decoding (since the last restart).
  int frames() const { return viterbi_.num_frames(); }
  // The frame number of the last AddFrame (-1 before the first or after Reset()).
  int last_frame() const { return last_frame_; }
  // How many different trajectories the last Predict() drew (0 if none).
  std::size_t distinct_trajectories_drawn() const { return distinct_drawn_; }
  const TrackerOptions& options() const { return options_; }

 private:
  struct FrameStates {
    int frame = 0;
    std::vector<Hypothesis> states;
    std::vector<tracking::LocationArray> locations;
  };
  // The stored frame of a trajectory frame index (list_viterbi.h).
  const FrameStates& StoredFrame(int viterbi_frame) const;
  Hypothesis StateOf(int viterbi_frame, int state, double score) const;
  void Restart();
  // TrackerOptions::facing_weight, before `states` enter the trellis.
  void AddFacingTerm(const std::vector<Hypothesis>& states, std::vector<double>* emission) const;

  sq::BodyShape shape_;
  TrackerOptions options_;
  tracking::TransitionModel model_;
  tracking::ListViterbi viterbi_;
  std::vector<FrameStates> frames_;  // ring of the last `window` frames, by viterbi frame % window
  std::vector<tracking::Trajectory> best_;  // the K best of the current frame
  int last_frame_ = -1;
  std::size_t distinct_drawn_ = 0;
};

}  // namespace mvpose
