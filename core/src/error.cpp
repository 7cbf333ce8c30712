#include <moldcell/core/error.hpp>

#include <string>

namespace moldcell::core {

std::string_view to_string(ErrorCode code) {
  switch (code) {
    case ErrorCode::InvalidArgument:
      return "invalid argument";
    case ErrorCode::FileNotFound:
      return "file not found";
    case ErrorCode::Io:
      return "i/o error";
    case ErrorCode::Parse:
      return "parse error";
    case ErrorCode::InvalidMesh:
      return "invalid mesh";
    case ErrorCode::Unrepairable:
      return "unrepairable mesh";
    case ErrorCode::Config:
      return "config error";
    case ErrorCode::Unsupported:
      return "unsupported";
    case ErrorCode::Device:
      return "device error";
    case ErrorCode::Timeout:
      return "timeout";
    case ErrorCode::Cancelled:
      return "cancelled";
    case ErrorCode::Internal:
      return "internal error";
  }
  return "unknown error";
}

void assertion_failed(const char* expr, const char* file, int line) {
  throw AssertionFailure(std::string(file) + ":" + std::to_string(line) + ": assertion failed: " + expr);
}

}  // namespace moldcell::core
