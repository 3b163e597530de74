// Small text helpers of the command line and its JSON output, shared by the one-frame and the replay modes.
#pragma once

#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

namespace gnv2 {

std::vector<std::string> split_commas(const std::string& s);
double number(const std::string& flag, const std::string& value);  // throws std::invalid_argument naming the flag
std::string quoted(const std::string& s);                            // a JSON string
std::string num(double v, int digits = 9);  // 9 significant digits: a float32 survives the round trip exactly

// The exit codes of every mode: a bad flag (std::invalid_argument from `parse`) prints the message and the
// usage, 2; a failure while running (any std::exception from `run`) prints one line, 1.
template <typename Parse, typename Run>
int cli_main(Parse parse, Run run, const char* usage) {
    decltype(parse()) args;
    try {
        args = parse();
    } catch (const std::invalid_argument& e) {
        std::cerr << "slam_frontend: " << e.what() << "\n" << usage;
        return 2;
    }
    try {
        return run(args);
    } catch (const std::exception& e) {
        std::cout.flush();
        std::cerr << "slam_frontend: " << e.what() << "\n";
    }
    return 1;
}

}  // namespace gnv2
