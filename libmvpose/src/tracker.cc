#include "mvpose/tracker.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <numbers>
#include <limits>
#include <stdexcept>

namespace mvpose {
namespace {

tracking::ListViterbiOptions ViterbiOptions(const TrackerOptions& o) {
  tracking::ListViterbiOptions v;
  v.k = o.trajectories;
  v.window = o.window;
  v.lambda = o.lambda;
  v.delay = o.delay;
  v.mode = tracking::ViterbiWindowMode::kIncremental;
  return v;
}

const TrackerOptions& Checked(const TrackerOptions& o) {
  std::string why;
  if (!o.IsValid(&why)) throw std::invalid_argument("TrackerOptions: " + why);
  return o;
}

bool LocationsUnset(const Hypothesis& h) {
  return std::all_of(h.locations.begin(), h.locations.end(),
                     [](const Eigen::Vector3d& v) { return v.isZero(0.0); });
}

// A per-frame seed for the predictions (SplitMix64 finaliser).
std::uint64_t FrameSeed(std::uint32_t seed, int frame) {
  std::uint64_t z = (static_cast<std::uint64_t>(seed) << 32) ^ static_cast<std::uint32_t>(frame);
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

}  // namespace

bool TrackerOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (trajectories < 1 || trajectories > 4096) return fail("trajectories must be in 1..4096");
  if (window < 1) return fail("window must be >= 1");
  if (!std::isfinite(lambda) || lambda < 0) return fail("lambda must be finite and >= 0");
  if (delay < 0 || delay >= window) return fail("delay must be in 0..window-1");
  if (states_per_frame < 1) return fail("states_per_frame must be >= 1");
  if (predictions < 0) return fail("predictions must be >= 0");
  if (!std::isfinite(heading_weight) || heading_weight < 0) return fail("heading_weight must be finite and >= 0");
  if (!std::isfinite(facing_weight) || facing_weight < 0) return fail("facing_weight must be finite and >= 0");
  if (facing_frames < 2) return fail("facing_frames must be >= 2");
  if (!std::isfinite(facing_min_speed) || facing_min_speed < 0) return fail("facing_min_speed must be finite and >= 0");
  if (emission != Emission::kLikelihood && emission != Emission::kProbability)
    return fail("emission must be kLikelihood or kProbability");
  std::string p;
  if (!prediction.IsValid(&p)) return fail("prediction: " + p);
  return true;
}

SequenceTracker::SequenceTracker(const sq::BodyShape& shape, TrackerOptions options,
                                 const tracking::TransitionModel& model)
    : shape_(shape), options_(Checked(options)), model_(model), viterbi_(ViterbiOptions(options_)) {
  std::string why;
  if (!shape_.IsValid(&why)) throw std::invalid_argument("SequenceTracker: invalid body shape: " + why);
  if (model_.empty()) throw std::invalid_argument("SequenceTracker: the transition model is empty");
  frames_.resize(static_cast<std::size_t>(options_.window));
}

void SequenceTracker::Restart() {
  viterbi_.Reset();
  best_.clear();
  distinct_drawn_ = 0;
  for (FrameStates& f : frames_) {
    f.states.clear();
    f.locations.clear();
  }
}

void SequenceTracker::Reset() {
  Restart();
  last_frame_ = -1;
}

void SequenceTracker::SetShape(const sq::BodyShape& shape) {
  std::string why;
  if (!shape.IsValid(&why)) throw std::invalid_argument("SequenceTracker::SetShape: invalid body shape: " + why);
  shape_ = shape;
}

const SequenceTracker::FrameStates& SequenceTracker::StoredFrame(int viterbi_frame) const {
  assert(viterbi_frame >= 0 && viterbi_frame <= viterbi_.current_frame() &&
         viterbi_frame > viterbi_.current_frame() - options_.window);
  return frames_[static_cast<std::size_t>(viterbi_frame % options_.window)];
}

Hypothesis SequenceTracker::StateOf(int viterbi_frame, int state, double score) const {
  Hypothesis h = StoredFrame(viterbi_frame).states.at(static_cast<std::size_t>(state));
  h.log_score = score;
  return h;
}

TrackerOutput SequenceTracker::AddFrame(int frame, std::vector<Hypothesis> states) {
  std::vector<Hypothesis> detections, predictions;
  for (Hypothesis& h : states) (h.source_view >= 0 ? detections : predictions).push_back(std::move(h));
  return AddFrame(frame, std::move(detections), std::move(predictions));
}

TrackerOutput SequenceTracker::AddFrame(int frame, std::vector<Hypothesis> detections,
                                        std::vector<Hypothesis> predictions) {
  if (last_frame_ >= 0 && frame <= last_frame_)
    throw std::invalid_argument("SequenceTracker::AddFrame: frame " + std::to_string(frame) +
                                " does not follow frame " + std::to_string(last_frame_) +
                                " (frames must increase; Reset() starts anew)");
  // The motion prior links consecutive frames only: a gap starts anew.
  if (last_frame_ >= 0 && frame != last_frame_ + 1) Restart();

  if (static_cast<int>(detections.size()) > options_.states_per_frame)
    detections.resize(static_cast<std::size_t>(options_.states_per_frame));
  std::vector<Hypothesis> states = std::move(detections);
  states.reserve(states.size() + predictions.size());
  for (Hypothesis& p : predictions) states.push_back(std::move(p));

  // Validate before anything changes.
  std::vector<double> emission(states.size());
  for (std::size_t j = 0; j < states.size(); ++j) {
    Hypothesis& h = states[j];
    // The render cues (texture, (5.4)) multiply into either emission.
    const double e =
        (options_.emission == TrackerOptions::Emission::kLikelihood ? h.log_likelihood : h.log_render) + h.log_cues;
    if (std::isnan(e) || e == std::numeric_limits<double>::infinity())
      throw std::invalid_argument("SequenceTracker::AddFrame: state " + std::to_string(j) + " of frame " +
                                  std::to_string(frame) + " has emission " + std::to_string(e) +
                                  " (" +
                                  (options_.emission == TrackerOptions::Emission::kLikelihood ? "log_likelihood"
                                                                                               : "log_render") +
                                  " + log_cues), expected a finite number or -infinity");
    if (LocationsUnset(h)) {
      if (!h.pose.IsFinite())
        throw std::invalid_argument("SequenceTracker::AddFrame: state " + std::to_string(j) + " of frame " +
                                    std::to_string(frame) + " has a non-finite pose");
      FillLocations(shape_, &h);
    }
    for (const Eigen::Vector3d& l : h.locations)
      if (!l.allFinite())
        throw std::invalid_argument("SequenceTracker::AddFrame: state " + std::to_string(j) + " of frame " +
                                    std::to_string(frame) + " has non-finite locations");
    emission[j] = e;
  }
  last_frame_ = frame;
  AddFacingTerm(states, &emission);

  TrackerOutput out;
  out.frame = frame;
  const bool any_finite =
      std::any_of(emission.begin(), emission.end(), [](double e) { return e > -std::numeric_limits<double>::infinity(); });
  if (!any_finite) {  // no person (or nothing possible): the trellis restarts
    Restart();
    return out;
  }

  std::vector<tracking::LocationArray> locations(states.size());
  for (std::size_t j = 0; j < states.size(); ++j) locations[j] = states[j].locations;
  Eigen::MatrixXf transition;
  if (viterbi_.num_frames() > 0) {
    // Unweighted log p(j | i) (T4); the decoder applies lambda (T3').
    const FrameStates& prev = StoredFrame(viterbi_.current_frame());
    transition = model_.LogTransitionMatrix(prev.locations, locations, 1.0, options_.heading_weight);
  }
  viterbi_.AddFrame(std::move(emission), std::move(transition));
  FrameStates& slot = frames_[static_cast<std::size_t>(viterbi_.current_frame() % options_.window)];
  slot.frame = frame;
  slot.states = std::move(states);
  slot.locations = std::move(locations);

  best_ = viterbi_.Best(options_.trajectories);
  if (best_.empty()) {  // every path impossible (-infinity transitions)
    Restart();
    return out;
  }
  const int t = viterbi_.current_frame();
  out.has_pose = true;
  out.current = StateOf(t, best_[0].last_state(), best_[0].score);
  out.current.trajectory_rank = 0;
  std::vector<char> seen(StoredFrame(t).states.size(), 0);
  for (std::size_t k = 0; k < best_.size(); ++k) {
    const tracking::Trajectory& tr = best_[k];
    if (seen[static_cast<std::size_t>(tr.last_state())]) continue;
    seen[static_cast<std::size_t>(tr.last_state())] = 1;
    out.ranked.push_back(StateOf(t, tr.last_state(), tr.score));
    out.ranked.back().trajectory_rank = static_cast<int>(k);
  }
  const int delayed = t - options_.delay;
  if (delayed >= best_[0].first_frame) {
    out.delayed.emplace(StoredFrame(delayed).frame, StateOf(delayed, best_[0].StateAt(delayed), best_[0].score));
    out.delayed->second.trajectory_rank = 0;
  }
  return out;
}

std::optional<Eigen::Vector3d> SequenceTracker::BestMotion(int steps) const {
  if (best_.empty() || steps < 1) return std::nullopt;
  constexpr int kTorso = static_cast<int>(sq::Location::kTorsoCentre);
  const tracking::Trajectory& best = best_[0];
  const int t = viterbi_.current_frame();
  if (t - steps < best.first_frame) return std::nullopt;
  Eigen::Vector3d motion = StoredFrame(t).locations.at(best.last_state())[kTorso] -
                           StoredFrame(t - steps).locations.at(best.StateAt(t - steps))[kTorso];
  motion.z() = 0;
  return motion;
}

void SequenceTracker::AddFacingTerm(const std::vector<Hypothesis>& states, std::vector<double>* emission) const {
  if (!(options_.facing_weight > 0) || !model_.has_heading()) return;
  // Over the previous frame's best trajectory (this frame is not in yet).
  const std::optional<Eigen::Vector3d> motion = BestMotion(options_.facing_frames - 1);
  if (!motion) return;
  const double speed = motion->norm() / (options_.facing_frames - 1);
  if (speed < options_.facing_min_speed) return;
  for (std::size_t j = 0; j < states.size(); ++j) {
    const double alpha = tracking::TransitionModel::FacingAngle(states[j].locations, *motion);
    (*emission)[j] += options_.facing_weight * (model_.LogHeading(alpha, 100 * speed) + std::log(std::numbers::pi));
  }
}

std::vector<std::pair<int, Hypothesis>> SequenceTracker::BestPath() const {
  std::vector<std::pair<int, Hypothesis>> out;
  if (best_.empty()) return out;
  const tracking::Trajectory& tr = best_[0];
  for (std::size_t f = 0; f < tr.states.size(); ++f) {
    const int vf = tr.first_frame + static_cast<int>(f);
    out.emplace_back(StoredFrame(vf).frame, StateOf(vf, tr.states[f], tr.score));
  }
  return out;
}

std::vector<sq::UpperBodyPose> SequenceTracker::Predict() {
  distinct_drawn_ = 0;
  if (options_.predictions == 0 || best_.empty()) return {};
  std::vector<tracking::TrajectoryTrack> tracks(best_.size());
  for (std::size_t k = 0; k < best_.size(); ++k) {
    const tracking::Trajectory& tr = best_[k];
    tracking::TrajectoryTrack& track = tracks[k];
    track.score = tr.score;
    track.locations.resize(tr.states.size());
    for (std::size_t f = 0; f < tr.states.size(); ++f)
      track.locations[f] = StoredFrame(tr.first_frame + static_cast<int>(f)).locations.at(tr.states[f]);
    track.last_pose = StoredFrame(viterbi_.current_frame()).states.at(tr.last_state()).pose;
  }
  tracking::PredictionOptions po = options_.prediction;
  po.num_predictions = options_.predictions;
  tracking::PredictionReport report;
  const std::vector<tracking::Prediction> predictions =
      tracking::PredictPoses(shape_, tracks, po, FrameSeed(options_.seed, last_frame_), &report);
  distinct_drawn_ = static_cast<std::size_t>(report.distinct_trajectories);
  std::vector<sq::UpperBodyPose> out;
  out.reserve(predictions.size());
  for (const tracking::Prediction& p : predictions) out.push_back(p.pose);
  return out;
}

}  // namespace mvpose
