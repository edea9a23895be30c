// K-best decoding of the tracking HMM: the parallel List Viterbi algorithm
// (Seshadri & Sundberg 1994), method/tracking.md §3, (T5)-(T7), over a
// sliding window of frames with a variable number of states per frame.
//
// The caller feeds one frame at a time: the emission log-likelihoods of the
// frame's states and the transition log-probabilities log p(j | i) from the
// previous frame's states (a dense matrix or a callback evaluated once per
// pair); the decoder weights them by lambda (T3'). The HMM states' poses
// stay with the caller: states are indices into the caller's per-frame
// candidate list.
//
// Score of a path s_{t0..t}: J = sum_f e_f(s_f) + lambda * sum_{f>t0} log p(s_f | s_{f-1}).
//
// Deterministic tie order (equal scores): paths are ordered by score
// (descending), then by their states compared from the last frame backwards
// (smaller state index first: s_t, then s_{t-1}, ...). Every list of the
// decoder follows this order, so results do not depend on threading.
//
// Window (tracking.md open point 5):
//  - kIncremental (default): one List Viterbi pass from the first frame;
//    back-pointers are kept for the last `window` frames only, so every
//    trajectory is reported over (at most) the last `window` frames while
//    its score counts all frames since the decoding (re)started. The K best
//    are the K best full paths; two of them may coincide inside the window
//    when they differ only in older frames (rare once paths have collapsed).
//    Cost per frame: one merge step.
//  - kRerun: at every frame (T5)-(T7) are re-run over the last `window`
//    frames from a fresh start (T5) at t0 = t - window + 1, with the cached
//    emissions and transitions: the scores count exactly the window. Cost:
//    `window` merge steps per frame, and the window's transition matrices
//    stay in memory.
// The two agree while fewer than `window` frames have been added.
//
// A frame in which no state has a finite score (or that has no states)
// restarts the decoding at the next frame, as at the window start.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace mvpose::tracking {

enum class ViterbiWindowMode { kIncremental, kRerun };

struct ListViterbiOptions {
  int k = 500;            // K_traj: trajectories kept (per state and overall), 1..4096
  int window = 50;        // T: frames of the trajectories (>= 1)
  double lambda = 0.28;   // weight of the transition term (T3)
  int delay = 10;         // D: the delayed decision is for frame t - D (0 <= D < window)
  ViterbiWindowMode mode = ViterbiWindowMode::kIncremental;
  bool parallel = true;   // TBB over the states of a frame

  bool IsValid(std::string* why = nullptr) const;
};

struct Trajectory {
  double score = 0;         // J over the frames it covers (kRerun) or since the (re)start (kIncremental)
  int first_frame = 0;      // frame index of states.front()
  std::vector<int> states;  // state index per frame first_frame .. first_frame + states.size() - 1
  int end_rank = 0;         // its rank (0-based) in the list of its last state

  int last_state() const { return states.back(); }
  int StateAt(int frame) const { return states.at(frame - first_frame); }
};

class ListViterbi {
 public:
  // log p(j | i) for state i of the previous frame and j of the new one
  // (unweighted; -infinity = impossible). Called once per pair.
  using TransitionFn = std::function<double(int prev_state, int state)>;

  explicit ListViterbi(const ListViterbiOptions& options = {});  // std::invalid_argument if invalid

  // Adds frame t = num_frames(). `emission_log` has one entry per state
  // (finite or -infinity); `transition_log` is |S_{t-1}| x |S_t| with
  // entry (i, j) = log p(j | i), and is ignored for the first frame (pass
  // an empty matrix). std::invalid_argument for a NaN or +infinity, a wrong
  // matrix size, or more than 2^20 states.
  void AddFrame(std::vector<double> emission_log, Eigen::MatrixXf transition_log);
  // The same with log p(j | i) from a callback, evaluated once per pair. (A
  // separate name: an Eigen expression is callable and would be ambiguous.)
  void AddFrameByCallback(std::vector<double> emission_log, const TransitionFn& transition_log);

  int num_frames() const { return num_frames_; }
  int current_frame() const { return num_frames_ - 1; }
  int num_states() const { return num_states_; }  // of the current frame
  const ListViterbiOptions& options() const { return options_; }

  // The k best trajectories ending at the current frame (k <= options().k;
  // fewer if fewer paths exist), best first, back-tracked over the window.
  std::vector<Trajectory> Best(int k) const;
  // Their scores only (no back-tracking).
  std::vector<double> BestScores(int k) const;
  // The rank-1 trajectory's state at the current frame (output without
  // delay), -1 if there is none.
  int CurrentState() const;
  double BestScore() const;  // -infinity if none

  // The rank-1 trajectory's state at frame current_frame() - delay (the
  // delayed, practically final decision), if that frame is on it.
  struct Decision {
    int frame = 0;
    int state = -1;
  };
  std::optional<Decision> DelayedDecision() const;

  void Reset();

 private:
  struct FrameRecord {
    int frame = 0;
    int num_states = 0;
    bool start = true;              // no back-pointers (window or decoding start)
    std::vector<std::uint32_t> bp;  // num_states x k: (prev state << 12) | prev rank
  };
  struct Cached {  // kRerun: the inputs of a frame
    std::vector<double> emission;
    Eigen::MatrixXf transition;
  };

  void Start(const std::vector<double>& emission, FrameRecord* rec);
  void Step(const std::vector<double>& emission, const Eigen::MatrixXf& transition, FrameRecord* rec);
  void PushRecord(FrameRecord rec);
  Trajectory Backtrack(int state, int rank, double score) const;
  // (state, rank) of the k best entries, best first.
  std::vector<std::pair<int, int>> BestEntries(int k) const;

  ListViterbiOptions options_;
  int num_frames_ = 0;
  int num_states_ = 0;
  // Current lists: state j's entries at [j * k, j * k + counts_[j]), sorted.
  std::vector<double> scores_, prev_scores_;
  std::vector<int> counts_, prev_counts_;
  std::deque<FrameRecord> records_;  // the window, oldest first
  std::deque<Cached> cache_;         // kRerun only
};

}  // namespace mvpose::tracking
