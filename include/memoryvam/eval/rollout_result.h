#pragma once
// The files of per-episode rollout results (metrics/episode_result.h): JSON, JSON lines and CSV.
//
//   mvam::metrics::EpisodeResult r;   // filled by the closed-loop evaluator
//   mvam::eval::append_episode_jsonl(run_dir + "/episodes.jsonl", r);   // one line per finished episode
//   auto all = mvam::eval::read_episodes(run_dir + "/episodes.jsonl");  // .json, .jsonl or .csv
//
// The closed-loop evaluator fills one EpisodeResult per episode; everything in eval (success tables, timing,
// reports) consumes vectors of them. Appending JSON lines lets an interrupted evaluation resume: episodes already
// in the file are skipped by (task, seed, variant, backbone).
#include <string>
#include <vector>

#include "memoryvam/metrics/episode_result.h"

namespace mvam::eval {

/// Writes all episodes as one JSON array, atomically.
void write_episodes_json(const std::string& path, const std::vector<metrics::EpisodeResult>& episodes);
/// Appends one episode as a JSON line (flushed), creating the file if needed.
void append_episode_jsonl(const std::string& path, const metrics::EpisodeResult& episode);
/// Writes a CSV with a header row; the gate trace is one space-separated column. The task facts are left out
/// (their keys differ by task; the JSON files keep them). Atomic.
void write_episodes_csv(const std::string& path, const std::vector<metrics::EpisodeResult>& episodes);

/// Reads a file written by any writer above, chosen by extension (.json, .jsonl, .csv). Every record is
/// validated; a malformed one throws mvam::Error naming the file and the record (line) number.
std::vector<metrics::EpisodeResult> read_episodes(const std::string& path);

/// The JSON text of one episode (one line), and its inverse.
std::string episode_to_json(const metrics::EpisodeResult& episode);
metrics::EpisodeResult episode_from_json(const std::string& text, const std::string& origin);

}  // namespace mvam::eval
