// `telearm sessions` and `telearm export ID --csv`: the recordings the station writes (SQLite,
// see src/telearm/station/recorder.hpp). `replay` arrives with the robot backends.
#include "commands.hpp"

#include "telearm/station/recorder.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>

namespace telearm::cli {

namespace {
// $XDG_DATA_HOME/telearm/NAME, else ~/.local/share/telearm/NAME, else telearm-NAME here.
std::string data_path(const std::string& name) {
  if (const char* xdg = std::getenv("XDG_DATA_HOME"); xdg && *xdg) return std::string(xdg) + "/telearm/" + name;
  if (const char* home = std::getenv("HOME"); home && *home) return std::string(home) + "/.local/share/telearm/" + name;
  return "telearm-" + name;
}
}  // namespace

std::string default_recording_path() { return data_path("recordings.sqlite"); }

std::string default_calibration_path(const std::string& model_name) { return data_path("calibration-" + model_name + ".json"); }

void add_recording_commands(CLI::App& app) {
  struct Options {
    std::string db = default_recording_path();
    bool json = false, csv = false;
    std::int64_t id = 0;
  };
  auto o = std::make_shared<Options>();

  CLI::App* sessions = app.add_subcommand("sessions", "List the recorded sessions");
  sessions->add_option("--db", o->db, "Recording database")->capture_default_str();
  sessions->add_flag("--json", o->json, "Print JSON");
  sessions->callback([o] {
    const RecordingStore store(o->db);
    const auto all = store.sessions();
    if (o->json) {
      nlohmann::json out = nlohmann::json::array();
      for (const auto& s : all)
        out.push_back({{"id", s.id}, {"started_utc", s.started_utc}, {"model", s.model}, {"robot", s.robot},
                       {"note", s.note}, {"samples", s.samples}, {"events", s.events}, {"duration_s", s.duration_s}});
      std::puts(out.dump().c_str());
      return;
    }
    fmt::print("{:>4}  {:<20}  {:<12}  {:<10}  {:>8}  {:>9}  {}\n", "id", "started (UTC)", "model", "robot", "samples", "seconds", "note");
    for (const auto& s : all)
      fmt::print("{:>4}  {:<20}  {:<12}  {:<10}  {:>8}  {:>9.2f}  {}\n", s.id, s.started_utc, s.model, s.robot, s.samples, s.duration_s, s.note);
  });

  CLI::App* exp = app.add_subcommand("export", "Export one recorded session");
  exp->add_option("id", o->id, "Session id (see `telearm sessions`)")->required();
  exp->add_option("--db", o->db, "Recording database")->capture_default_str();
  exp->add_flag("--csv", o->csv, "CSV on stdout (the only format so far)");
  exp->callback([o] {
    if (!o->csv) throw std::invalid_argument("export: choose a format (--csv)");
    const RecordingStore store(o->db);
    const std::string csv = store.export_csv(o->id);
    std::fwrite(csv.data(), 1, csv.size(), stdout);
  });
}

}  // namespace telearm::cli
