// `telearm api-schema`: the station API's message registry (src/telearm/api) as JSON Schema, or
// as the UI's TypeScript declarations (web/src/api_types.ts is this output, checked by a test).
#include "commands.hpp"

#include "telearm/api/messages.hpp"

#include <cstdio>
#include <memory>

namespace telearm::cli {

void add_api_commands(CLI::App& app) {
  struct ApiCli {
    bool typescript = false;
    int dof = 0;
  };
  auto o = std::make_shared<ApiCli>();
  CLI::App* cmd = app.add_subcommand("api-schema", "Print every client -> station message (docs/api.md) as JSON Schema");
  cmd->add_flag("--typescript", o->typescript, "Print the UI's TypeScript message types instead (web/src/api_types.ts)");
  cmd->add_option("--dof", o->dof, "Fix per-joint array lengths for a model with this many joints (0: open)")->check(CLI::Range(0, 16));
  cmd->callback([o] {
    const std::string text = o->typescript ? api::typescript() : api::schema(o->dof).dump(2) + "\n";
    std::fwrite(text.data(), 1, text.size(), stdout);
  });
}

}  // namespace telearm::cli
