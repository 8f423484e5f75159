// Baseline for benchmarks/run.py: MRPT's COccupancyGridMap2D sonar insertion, timed.
//
// Reads a binary file of readings written by benchmarks/baselines.py (little-endian):
//   int64 count, float64 xmin, xmax, ymin, ymax, resolution, beam_width, max_range,
//   then count x float64 (x, y, theta, r) in the map frame (metres, radians).
// Inserts them in order as CObservationRange measurements (one observation per batch of
// readings, each with its own sensor pose, robot pose = identity), repeats the whole run
// `repeats` times on fresh maps, and prints one line per repeat: "seconds <wall> <cpu>"
// (wall-clock and processor seconds of the insertion).
// MRPT spans its cone from yaw - aperture to yaw, so the yaw given is theta + beam / 2.
// With a third argument, writes the final map there for the cone-agreement check: int32
// size_x, size_y, float64 x_min, y_min, then the cell probabilities (float32, row-major,
// row 0 = lowest y). The map grows when a cone reaches beyond its bounds, so give bounds
// that hold every cone.
//
// Build (done by benchmarks/baselines.py into a temporary folder, never committed):
//   g++ -O3 -march=native -std=c++17 -I/usr/include/mrpt/<module>/include ... \
//       sonar_insert.cpp -lmrpt-maps -lmrpt-obs -lmrpt-poses -lmrpt-math -lmrpt-core ...
#include <mrpt/maps/COccupancyGridMap2D.h>
#include <mrpt/obs/CObservationRange.h>
#include <mrpt/poses/CPose3D.h>

#include <chrono>
#include <ctime>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <vector>

int main(int argc, char** argv)
{
	if (argc < 3)
	{
		std::cerr << "usage: sonar_insert READINGS.bin REPEATS [MAP_OUT.f32]\n";
		return 2;
	}
	std::ifstream in(argv[1], std::ios::binary);
	int64_t count = 0;
	double head[7];
	in.read(reinterpret_cast<char*>(&count), sizeof count);
	in.read(reinterpret_cast<char*>(head), sizeof head);
	std::vector<double> data(4 * count);
	in.read(reinterpret_cast<char*>(data.data()), sizeof(double) * data.size());
	if (!in)
	{
		std::cerr << "error: " << argv[1] << ": truncated readings file\n";
		return 1;
	}
	const double xmin = head[0], xmax = head[1], ymin = head[2], ymax = head[3];
	const double res = head[4], beam = head[5], max_range = head[6];
	const int repeats = std::atoi(argv[2]);
	const int64_t batch = 256;

	// Observations are built once, outside the timing: only the insertion is timed.
	std::vector<mrpt::obs::CObservationRange> obs((count + batch - 1) / batch);
	for (int64_t i = 0; i < count; ++i)
	{
		auto& o = obs[i / batch];
		o.sensorConeApperture = static_cast<float>(beam);
		o.maxSensorDistance = static_cast<float>(max_range);
		o.minSensorDistance = 0.0f;
		mrpt::obs::CObservationRange::TMeasurement m;
		m.sensorID = 0;
		m.sensorPose = mrpt::math::TPose3D(
			data[4 * i], data[4 * i + 1], 0.0, data[4 * i + 2] + beam / 2, 0.0, 0.0);
		m.sensedDistance = static_cast<float>(data[4 * i + 3]);
		o.sensedData.push_back(m);
	}
	const mrpt::poses::CPose3D identity;
	for (int rep = 0; rep < repeats; ++rep)
	{
		mrpt::maps::COccupancyGridMap2D grid(xmin, xmax, ymin, ymax, res);
		grid.insertionOptions.maxDistanceInsertion = static_cast<float>(max_range);
		const auto start = std::chrono::steady_clock::now();
		const std::clock_t cpu_start = std::clock();
		for (const auto& o : obs) grid.insertObservation(o, identity);
		const std::chrono::duration<double> took = std::chrono::steady_clock::now() - start;
		const double cpu = static_cast<double>(std::clock() - cpu_start) / CLOCKS_PER_SEC;
		std::printf("seconds %.9f %.9f\n", took.count(), cpu);
		if (rep == repeats - 1 && argc > 3)
		{
			std::ofstream out(argv[3], std::ios::binary);
			const int32_t sx = grid.getSizeX(), sy = grid.getSizeY();
			out.write(reinterpret_cast<const char*>(&sx), sizeof sx);
			out.write(reinterpret_cast<const char*>(&sy), sizeof sy);
			const double x0 = grid.getXMin(), y0 = grid.getYMin();
			out.write(reinterpret_cast<const char*>(&x0), sizeof x0);
			out.write(reinterpret_cast<const char*>(&y0), sizeof y0);
			for (int32_t cy = 0; cy < sy; ++cy)
				for (int32_t cx = 0; cx < sx; ++cx)
				{
					const float p = grid.getCell(cx, cy);
					out.write(reinterpret_cast<const char*>(&p), sizeof p);
				}
		}
	}
	return 0;
}
