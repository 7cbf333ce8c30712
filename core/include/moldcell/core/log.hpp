#pragma once
// One named spdlog logger per module ("core", "planner", ...). Libraries only log through
// these; the application decides where the lines go (configure_logging in app).

#include <memory>
#include <string>

#include <spdlog/spdlog.h>

namespace moldcell::core {

/// The logger of a module, created on first use. Until the application adds sinks, lines go
/// nowhere (libraries never print).
std::shared_ptr<spdlog::logger> logger(const std::string& module);

/// Called by the application only: where every module's lines go, and from which level.
void set_log_sink(spdlog::sink_ptr sink, spdlog::level::level_enum level);

}  // namespace moldcell::core
