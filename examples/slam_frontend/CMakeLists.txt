# The gnv2 SLAM front-end example: C++17 on the OpenCV a Debian/Ubuntu system ships (libopencv-dev, 4.5+).
cmake_minimum_required(VERSION 3.13)
project(gnv2_slam_frontend LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs dnn features2d)
if(OpenCV_VERSION VERSION_LESS 4.5)
  message(FATAL_ERROR "OpenCV ${OpenCV_VERSION} found; the example needs 4.5 or newer (DNN ONNX import)")
endif()
message(STATUS "OpenCV ${OpenCV_VERSION} from ${OpenCV_DIR}")

add_executable(slam_frontend src/main.cpp src/detector.cpp src/dynamic_filter.cpp src/replay.cpp src/text.cpp
               src/track_frames.cpp src/tracker.cpp)
target_include_directories(slam_frontend PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(slam_frontend PRIVATE ${OpenCV_LIBS})
target_compile_options(slam_frontend PRIVATE -Wall -Wextra)
