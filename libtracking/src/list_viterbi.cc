#include "mvpose/tracking/list_viterbi.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace mvpose::tracking {
namespace {

constexpr int kRankBits = 12;
constexpr std::uint32_t kRankMask = (1u << kRankBits) - 1;
constexpr int kMaxStates = 1 << (32 - kRankBits);
constexpr double kNegInf = -std::numeric_limits<double>::infinity();

std::uint32_t Pack(int state, int rank) {
  return (static_cast<std::uint32_t>(state) << kRankBits) | static_cast<std::uint32_t>(rank);
}
int PackedState(std::uint32_t p) { return static_cast<int>(p >> kRankBits); }
int PackedRank(std::uint32_t p) { return static_cast<int>(p & kRankMask); }

// A candidate of the merge: score, then (a, b) = (previous state, previous
// rank) or (state, rank); smaller a, then b, first on equal scores
// (list_viterbi.h: the deterministic tie order).
struct Entry {
  double score;
  int a;
  int b;
};
// true if x comes before y.
inline bool Before(const Entry& x, const Entry& y) {
  if (x.score != y.score) return x.score > y.score;
  if (x.a != y.a) return x.a < y.a;
  return x.b < y.b;
}
// std heap comparator: the top is the entry that comes first.
struct HeapLess {
  bool operator()(const Entry& x, const Entry& y) const { return Before(y, x); }
};

void CheckEmission(const std::vector<double>& e, int frame) {
  if (static_cast<long long>(e.size()) >= kMaxStates)
    throw std::invalid_argument("ListViterbi::AddFrame: frame " + std::to_string(frame) + " has " +
                                std::to_string(e.size()) + " states, at most " +
                                std::to_string(kMaxStates - 1) + " are supported");
  for (std::size_t j = 0; j < e.size(); ++j)
    if (std::isnan(e[j]) || e[j] == std::numeric_limits<double>::infinity())
      throw std::invalid_argument("ListViterbi::AddFrame: emission_log[" + std::to_string(j) + "] of frame " +
                                  std::to_string(frame) + " is " + std::to_string(e[j]) +
                                  ", expected a finite number or -infinity");
}

}  // namespace

bool ListViterbiOptions::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (k < 1 || k > static_cast<int>(kRankMask) + 1) return fail("k must be in 1..4096");
  if (window < 1) return fail("window must be >= 1");
  if (!std::isfinite(lambda)) return fail("lambda must be finite");
  if (delay < 0 || delay >= window) return fail("delay must be in 0..window-1");
  return true;
}

ListViterbi::ListViterbi(const ListViterbiOptions& options) : options_(options) {
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("ListViterbiOptions: " + why);
}

void ListViterbi::Reset() {
  num_frames_ = 0;
  num_states_ = 0;
  scores_.clear();
  prev_scores_.clear();
  counts_.clear();
  prev_counts_.clear();
  records_.clear();
  cache_.clear();
}

// (T5): a list of one entry per state with a finite emission.
void ListViterbi::Start(const std::vector<double>& emission, FrameRecord* rec) {
  const int n = static_cast<int>(emission.size());
  const int K = options_.k;
  rec->num_states = n;
  rec->start = true;
  rec->bp.clear();
  scores_.assign(static_cast<std::size_t>(n) * K, kNegInf);
  counts_.assign(n, 0);
  for (int j = 0; j < n; ++j) {
    if (emission[j] == kNegInf) continue;
    scores_[static_cast<std::size_t>(j) * K] = emission[j];
    counts_[j] = 1;
  }
  num_states_ = n;
}

// (T6): the K best extensions per state by a heap merge of the previous
// frame's sorted lists (tracking.md §3).
void ListViterbi::Step(const std::vector<double>& emission, const Eigen::MatrixXf& transition,
                       FrameRecord* rec) {
  std::swap(scores_, prev_scores_);
  std::swap(counts_, prev_counts_);
  const int n_prev = static_cast<int>(prev_counts_.size());
  const int n = static_cast<int>(emission.size());
  const int K = options_.k;
  const double lambda = options_.lambda;
  assert(transition.rows() == n_prev && transition.cols() == n);
  rec->num_states = n;
  rec->start = false;
  rec->bp.assign(static_cast<std::size_t>(n) * K, 0);
  scores_.assign(static_cast<std::size_t>(n) * K, kNegInf);
  counts_.assign(n, 0);
  std::vector<int> live;  // previous states with a non-empty list
  for (int i = 0; i < n_prev; ++i)
    if (prev_counts_[i] > 0) live.push_back(i);

  auto merge = [&](int j, std::vector<Entry>& heap) {
    if (emission[j] == kNegInf) return;
    heap.clear();
    const float* col = transition.col(j).data();
    for (int i : live) {
      if (col[i] == -std::numeric_limits<float>::infinity()) continue;
      heap.push_back({prev_scores_[static_cast<std::size_t>(i) * K] + lambda * static_cast<double>(col[i]), i, 0});
    }
    // Only the K best heads can contribute: every entry of another list
    // comes after its own head, hence after all of them.
    if (static_cast<int>(heap.size()) > K) {
      std::nth_element(heap.begin(), heap.begin() + (K - 1), heap.end(), Before);
      heap.resize(K);
    }
    std::make_heap(heap.begin(), heap.end(), HeapLess{});
    double* out = &scores_[static_cast<std::size_t>(j) * K];
    std::uint32_t* bp = &rec->bp[static_cast<std::size_t>(j) * K];
    int c = 0;
    while (c < K && !heap.empty()) {
      std::pop_heap(heap.begin(), heap.end(), HeapLess{});
      const Entry top = heap.back();
      heap.pop_back();
      out[c] = emission[j] + top.score;
      bp[c] = Pack(top.a, top.b);
      ++c;
      const int l = top.b + 1;
      if (l < prev_counts_[top.a]) {
        heap.push_back({prev_scores_[static_cast<std::size_t>(top.a) * K + l] +
                            lambda * static_cast<double>(col[top.a]),
                        top.a, l});
        std::push_heap(heap.begin(), heap.end(), HeapLess{});
      }
    }
    counts_[j] = c;
  };
  if (options_.parallel) {
    tbb::parallel_for(tbb::blocked_range<int>(0, n, 8), [&](const tbb::blocked_range<int>& r) {
      std::vector<Entry> heap;
      heap.reserve(live.size() + 1);
      for (int j = r.begin(); j < r.end(); ++j) merge(j, heap);
    });
  } else {
    std::vector<Entry> heap;
    heap.reserve(live.size() + 1);
    for (int j = 0; j < n; ++j) merge(j, heap);
  }
  num_states_ = n;
}

void ListViterbi::PushRecord(FrameRecord rec) {
  records_.push_back(std::move(rec));
  while (static_cast<int>(records_.size()) > options_.window) records_.pop_front();
}

void ListViterbi::AddFrameByCallback(std::vector<double> emission_log, const TransitionFn& transition_log) {
  Eigen::MatrixXf m;
  if (num_frames_ > 0) {
    m.resize(num_states_, static_cast<Eigen::Index>(emission_log.size()));
    for (Eigen::Index j = 0; j < m.cols(); ++j)
      for (Eigen::Index i = 0; i < m.rows(); ++i)
        m(i, j) = static_cast<float>(transition_log(static_cast<int>(i), static_cast<int>(j)));
  }
  AddFrame(std::move(emission_log), std::move(m));
}

void ListViterbi::AddFrame(std::vector<double> emission_log, Eigen::MatrixXf transition_log) {
  const int t = num_frames_;
  CheckEmission(emission_log, t);
  const int n = static_cast<int>(emission_log.size());
  bool has_live = false;
  for (int c : counts_) has_live = has_live || c > 0;
  const bool start = t == 0 || !has_live;
  if (t > 0) {
    if (transition_log.rows() != num_states_ || transition_log.cols() != n)
      throw std::invalid_argument("ListViterbi::AddFrame: transition_log of frame " + std::to_string(t) +
                                  " is " + std::to_string(transition_log.rows()) + "x" +
                                  std::to_string(transition_log.cols()) + ", expected " +
                                  std::to_string(num_states_) + "x" + std::to_string(n) +
                                  " (previous x current states)");
    const float* d = transition_log.data();
    for (Eigen::Index q = 0; q < transition_log.size(); ++q)
      if (std::isnan(d[q]) || d[q] == std::numeric_limits<float>::infinity())
        throw std::invalid_argument("ListViterbi::AddFrame: transition_log of frame " + std::to_string(t) +
                                    " holds NaN or +infinity at (" +
                                    std::to_string(q % std::max<Eigen::Index>(1, transition_log.rows())) + ", " +
                                    std::to_string(q / std::max<Eigen::Index>(1, transition_log.rows())) + ")");
  }

  if (options_.mode == ViterbiWindowMode::kIncremental) {
    FrameRecord rec;
    rec.frame = t;
    if (start) {
      Start(emission_log, &rec);
    } else {
      Step(emission_log, transition_log, &rec);
    }
    PushRecord(std::move(rec));
  } else {
    // kRerun: cache the inputs; a restart drops everything before it.
    if (start) cache_.clear();
    cache_.push_back({std::move(emission_log), std::move(transition_log)});
    while (static_cast<int>(cache_.size()) > options_.window) cache_.pop_front();
    records_.clear();
    const int first = t - static_cast<int>(cache_.size()) + 1;
    for (int f = 0; f < static_cast<int>(cache_.size()); ++f) {
      FrameRecord rec;
      rec.frame = first + f;
      if (f == 0) {
        Start(cache_[f].emission, &rec);
      } else {
        bool alive = false;
        for (int c : counts_) alive = alive || c > 0;
        if (alive) {
          Step(cache_[f].emission, cache_[f].transition, &rec);
        } else {
          Start(cache_[f].emission, &rec);
        }
      }
      records_.push_back(std::move(rec));
    }
    cache_.front().transition.resize(0, 0);  // never used again (the window starts there)
  }
  num_frames_ = t + 1;
}

std::vector<std::pair<int, int>> ListViterbi::BestEntries(int k) const {
  std::vector<std::pair<int, int>> out;
  if (k <= 0 || num_frames_ == 0) return out;
  k = std::min(k, options_.k);
  const int K = options_.k;
  std::vector<Entry> heap;
  for (int j = 0; j < num_states_; ++j)
    if (counts_[j] > 0) heap.push_back({scores_[static_cast<std::size_t>(j) * K], j, 0});
  std::make_heap(heap.begin(), heap.end(), HeapLess{});
  while (static_cast<int>(out.size()) < k && !heap.empty()) {
    std::pop_heap(heap.begin(), heap.end(), HeapLess{});
    const Entry top = heap.back();
    heap.pop_back();
    out.emplace_back(top.a, top.b);
    if (top.b + 1 < counts_[top.a]) {
      heap.push_back({scores_[static_cast<std::size_t>(top.a) * K + top.b + 1], top.a, top.b + 1});
      std::push_heap(heap.begin(), heap.end(), HeapLess{});
    }
  }
  return out;
}

Trajectory ListViterbi::Backtrack(int state, int rank, double score) const {
  Trajectory tr;
  tr.score = score;
  tr.end_rank = rank;
  const int K = options_.k;
  std::vector<int> rev{state};
  int j = state, r = rank;
  int idx = static_cast<int>(records_.size()) - 1;
  while (idx > 0 && !records_[idx].start) {
    const std::uint32_t p = records_[idx].bp[static_cast<std::size_t>(j) * K + r];
    j = PackedState(p);
    r = PackedRank(p);
    rev.push_back(j);
    --idx;
  }
  tr.first_frame = records_.back().frame - static_cast<int>(rev.size()) + 1;
  tr.states.assign(rev.rbegin(), rev.rend());
  return tr;
}

std::vector<Trajectory> ListViterbi::Best(int k) const {
  std::vector<Trajectory> out;
  for (const auto& [j, r] : BestEntries(k))
    out.push_back(Backtrack(j, r, scores_[static_cast<std::size_t>(j) * options_.k + r]));
  return out;
}

std::vector<double> ListViterbi::BestScores(int k) const {
  std::vector<double> out;
  for (const auto& [j, r] : BestEntries(k)) out.push_back(scores_[static_cast<std::size_t>(j) * options_.k + r]);
  return out;
}

int ListViterbi::CurrentState() const {
  const auto e = BestEntries(1);
  return e.empty() ? -1 : e[0].first;
}

double ListViterbi::BestScore() const {
  const auto s = BestScores(1);
  return s.empty() ? kNegInf : s[0];
}

std::optional<ListViterbi::Decision> ListViterbi::DelayedDecision() const {
  const int frame = current_frame() - options_.delay;
  if (frame < 0) return std::nullopt;
  const auto best = Best(1);
  if (best.empty() || frame < best[0].first_frame) return std::nullopt;
  return Decision{frame, best[0].StateAt(frame)};
}

}  // namespace mvpose::tracking
