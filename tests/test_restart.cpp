// Checkpoint / restart and instability of `perigrain run`, end to end:
//  - a run killed (SIGKILL) or stopped (SIGTERM) and continued with --restart ends
//    bitwise identical to the uninterrupted run: history.csv, state_checksum and
//    fields.h5 byte for byte, with another layout, thread count or rank count;
//  - a directory killed before its first checkpoint starts again from the beginning;
//  - a checkpoint of another scene, a damaged one, a finished run and bad
//    arguments are refused with exit 2 and a message;
//  - a time step above the stability bound stops the run within a few steps with
//    exit 3, a message naming step, node and cause, and diagnostic.json; an SI
//    scene's message quotes the node in SI units;
//  - the event solver stops on SIGTERM; a residual ligament no longer keeps the
//    snap-back solver loading (the run's end states, with the restart's).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <regex>
#include <string>
#include <vector>

#include "harness/run/units.hpp"
#include "harness/sample/sample.hpp"
#include "harness/solvers/snapback/snapback_solver.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "support/checkpointed_scene.hpp"
#include "support/run_process.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace perigrain_test;

namespace {

const bool kMpiAllowed = perigrain_test::allowMpiAsRootAndOversubscribed();

const std::string& kScene = kCheckpointedScene;

json readJson(const fs::path& p) { return json::parse(readFile(p), nullptr, false); }

class Restart : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    root_ = fs::temp_directory_path() /
            (std::string("perigrain_restart_") + info->name() + "_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_ / "work");
    writeFile(root_ / "work" / "scene.toml", kScene);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(root_, ec);
  }
  fs::path work() const { return root_ / "work"; }
  ProcResult run(const std::vector<std::string>& args, std::map<std::string, std::string> env = {},
                 const SignalPlan& stop = {}) {
    return runPerigrain(args, work(), root_ / "capture", std::move(env), 300, stop);
  }
  // The uninterrupted reference run.
  fs::path reference() {
    const fs::path dir = work() / "reference";
    const ProcResult r = run({"run", "scene.toml", "--quiet", "--out", dir.string()});
    EXPECT_EQ(r.exit_code, 0) << r.describe();
    return dir;
  }
  // Same outputs, byte for byte, as the reference; no checkpoint or temporary left.
  void expectSameRun(const fs::path& ref, const fs::path& dir, bool same_h5_bytes = true) {
    EXPECT_EQ(readFile(ref / "history.csv"), readFile(dir / "history.csv")) << dir;
    const json a = readJson(ref / "summary.json"), b = readJson(dir / "summary.json");
    ASSERT_TRUE(a.is_object() && b.is_object());
    EXPECT_EQ(a.at("state_checksum"), b.at("state_checksum"));
    EXPECT_EQ(a.at("steps"), b.at("steps"));
    EXPECT_EQ(a.at("broken_bonds"), b.at("broken_bonds"));
    EXPECT_TRUE(b.at("full_failure").get<bool>());
    if (same_h5_bytes) EXPECT_TRUE(readFile(ref / "fields.h5") == readFile(dir / "fields.h5")) << "fields.h5 differs";
    for (const auto& rel : listTree(dir)) {
      EXPECT_FALSE(rel.ends_with(".tmp") || rel.ends_with(".partial") || rel.ends_with(".restart")) << rel;
      EXPECT_FALSE(rel.starts_with("ckpt")) << rel << " left after the run ended";
    }
  }
  fs::path root_;
};

TEST_F(Restart, AfterSigkillWithAnotherLayoutAndThreadsIsBitwiseIdentical) {
  const fs::path ref = reference();
  const fs::path dir = work() / "killed";
  // SIGKILL once two checkpoints exist (and a little later: mid-way between two;
  // the whole run's physics takes ~0.3 s on an idle core, so a later kill could
  // land after the run had removed its checkpoints, while it drew its figures).
  const ProcResult killed = run({"run", "scene.toml", "--quiet", "--out", dir.string()}, {},
                                SignalPlan{SIGKILL, dir / "ckpt.prev.bin", 0.02});
  ASSERT_EQ(killed.term_signal, SIGKILL) << "the run ended before it was killed: " << killed.describe();
  ASSERT_TRUE(fs::exists(dir / "ckpt.bin"));
  const ProcResult r = run({"run", "--restart", dir.string(), "--layout", "csr"}, {{"OMP_NUM_THREADS", "2"}});
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  EXPECT_TRUE(contains(r.err, "continuing from the checkpoint at step")) << r.err;
  expectSameRun(ref, dir);
  const json s = readJson(dir / "summary.json");
  EXPECT_GE(s.at("restarted_from_step").get<std::int64_t>(), 600);
  EXPECT_EQ(s.at("layout"), "csr");
}

TEST_F(Restart, SigtermWritesACheckpointAndTheRunContinues) {
  const fs::path ref = reference();
  const fs::path dir = work() / "stopped";
  const ProcResult stopped = run({"run", "scene.toml", "--quiet", "--out", dir.string()}, {},
                                 SignalPlan{SIGTERM, dir / "ckpt.bin", 0.02});
  ASSERT_EQ(stopped.exit_code, 128 + SIGTERM) << stopped.describe();
  ASSERT_TRUE(fs::exists(dir / "ckpt.bin"));
  const json s = readJson(dir / "summary.json");
  EXPECT_EQ(s.at("stop_signal"), SIGTERM);
  EXPECT_TRUE(contains(s.at("stop_reason").get<std::string>(), "checkpoint written")) << s.dump(2);
  const ProcResult r = run({"run", "--restart", dir.string(), "--layout", "mask", "--quiet"});
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  expectSameRun(ref, dir);
}

#ifdef MPIEXEC
TEST_F(Restart, SerialCheckpointContinuesOnTwoRanks) {
  const fs::path ref = reference();
  const fs::path dir = work() / "to_mpi";
  const ProcResult stopped = run({"run", "scene.toml", "--quiet", "--out", dir.string()}, {},
                                 SignalPlan{SIGTERM, dir / "ckpt.prev.bin", 0.0});
  ASSERT_EQ(stopped.exit_code, 128 + SIGTERM) << stopped.describe();
  const ProcResult r = runProgram(MPIEXEC, {"-n", "2", PERIGRAIN_BIN, "run", "--restart", dir.string(), "--quiet"},
                                  work(), root_ / "capture");
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  // Parallel HDF5 lays the file out differently: same datasets, other bytes
  // (test_mpi_driver compares the datasets); history and checksum are bitwise.
  expectSameRun(ref, dir, /*same_h5_bytes=*/false);
}

// The other way: a checkpoint gathered from 2 ranks (both stop at the same step,
// whichever got the signal) continues serially. The SIGTERM goes to the ranks, as a
// batch system's scancel/time limit sends it: Open MPI 4.1.4's mpiexec here did not
// reliably pass a SIGTERM sent to it on to the ranks (docs/reliability.md).
TEST_F(Restart, TwoRankCheckpointContinuesSerially) {
  const fs::path ref = reference();
  const fs::path dir = work() / "from_mpi";
  const ProcResult stopped =
      runProgram(MPIEXEC, {"-n", "2", PERIGRAIN_BIN, "run", "scene.toml", "--quiet", "--out", dir.string()}, work(),
                 root_ / "capture", {}, 300, SignalPlan{SIGTERM, dir / "ckpt.prev.bin", 0.0, /*to_children=*/true});
  ASSERT_FALSE(stopped.timed_out) << stopped.describe();
  const json s = readJson(dir / "summary.json");
  ASSERT_TRUE(s.is_object()) << stopped.describe();
  ASSERT_EQ(s.at("stop_signal"), SIGTERM) << s.dump(2);
  EXPECT_EQ(s.at("ranks"), 2);
  const ProcResult r = run({"run", "--restart", dir.string(), "--quiet"});
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  expectSameRun(ref, dir, /*same_h5_bytes=*/false);
}

// A lost rank: one of 2 or 3 ranks SIGKILLed after the second checkpoint ends the
// whole job within seconds (mpiexec takes the others down), and --restart from the
// checkpoint, serially or at another rank count, ends with the uninterrupted run's state.
TEST_F(Restart, LostRankEndsTheJobAndTheCheckpointContinues) {
  const fs::path ref = reference();
  for (const int ranks : {2, 3}) {
    SCOPED_TRACE(std::to_string(ranks) + " ranks");
    const fs::path dir = work() / ("lost_rank_" + std::to_string(ranks));
    const ProcResult lost = runProgram(
        MPIEXEC, {"-n", std::to_string(ranks), PERIGRAIN_BIN, "run", "scene.toml", "--quiet", "--out", dir.string()},
        work(), root_ / "capture", {}, 120,
        SignalPlan{SIGKILL, dir / "ckpt.prev.bin", 0.0, /*to_children=*/true, /*only_child=*/ranks - 1});
    ASSERT_FALSE(lost.timed_out) << "the job did not end after losing a rank: " << lost.describe();
    EXPECT_NE(lost.exit_code, 0) << lost.describe();
    ASSERT_FALSE(fs::exists(dir / "summary.json")) << "the run finished before the rank was killed";
    ASSERT_TRUE(fs::exists(dir / "ckpt.bin"));
    const std::vector<std::string> again =
        ranks == 2 ? std::vector<std::string>{"run", "--restart", dir.string(), "--quiet"}
                   : std::vector<std::string>{"-n", "2", PERIGRAIN_BIN, "run", "--restart", dir.string(), "--quiet"};
    const ProcResult r = ranks == 2 ? run(again) : runProgram(MPIEXEC, again, work(), root_ / "capture");
    ASSERT_EQ(r.exit_code, 0) << r.describe();
    expectSameRun(ref, dir, /*same_h5_bytes=*/false);
  }
}
#endif

TEST_F(Restart, KilledBeforeTheFirstCheckpointStartsFromTheBeginning) {
  const fs::path ref = reference();
  const fs::path dir = work() / "early";
  // No checkpoints at all (output.checkpoint_* do not change the physics), killed mid-run.
  const ProcResult killed =
      run({"run", "scene.toml", "--quiet", "--out", dir.string(), "--set", "output.checkpoint_every=0", "--set",
           "output.checkpoint_minutes=0"},
          {}, SignalPlan{SIGKILL, dir / "fields.h5.partial", 0.05});  // the run takes ~0.3 s on an idle core
  ASSERT_EQ(killed.term_signal, SIGKILL) << killed.describe();
  ASSERT_FALSE(fs::exists(dir / "ckpt.bin"));
  ASSERT_FALSE(fs::exists(dir / "summary.json")) << "killed after the run had ended: the test proves nothing";
  const ProcResult r = run({"run", "--restart", dir.string()});
  ASSERT_EQ(r.exit_code, 0) << r.describe();
  EXPECT_TRUE(contains(r.err, "holds no checkpoint")) << r.err;
  EXPECT_EQ(readFile(ref / "history.csv"), readFile(dir / "history.csv"));
  EXPECT_EQ(readJson(ref / "summary.json").at("state_checksum"), readJson(dir / "summary.json").at("state_checksum"));
}

TEST_F(Restart, RefusesOtherSceneDamagedCheckpointFinishedRunAndBadArguments) {
  const fs::path dir = work() / "stopped";
  const ProcResult stopped = run({"run", "scene.toml", "--quiet", "--out", dir.string()}, {},
                                 SignalPlan{SIGTERM, dir / "ckpt.prev.bin", 0.0});
  ASSERT_EQ(stopped.exit_code, 128 + SIGTERM) << stopped.describe();
  auto expectRefused = [&](const std::vector<std::string>& args, const std::string& needle) {
    const ProcResult r = run(args);
    EXPECT_EQ(r.exit_code, 2) << r.describe();
    EXPECT_EQ(r.term_signal, 0) << r.describe();
    EXPECT_TRUE(contains(r.err, needle)) << "expected '" << needle << "' in: " << r.err;
  };
  // Bad arguments.
  expectRefused({"run", "--restart", (work() / "nowhere").string()}, "no such directory");
  expectRefused({"run", "--restart", dir.string(), "--set", "sample.grains.phi=0.4"}, "--set cannot change");
  expectRefused({"run", "scene.toml", "--restart", dir.string()}, "uses its own scene");
  expectRefused({"run", "--restart", dir.string(), "--out", "elsewhere"}, "stay in DIR");
  expectRefused({"run", "--restart", work().string()}, "no scene.resolved.toml");
  // Another scene: the resolved scene edited after the checkpoint was written.
  const fs::path other = work() / "other";
  fs::copy(dir, other, fs::copy_options::recursive);
  std::string text = readFile(other / "scene.resolved.toml");
  const auto at = text.find("psi = 0.25");
  ASSERT_NE(at, std::string::npos) << text;
  text.replace(at, 10, "psi = 0.5");
  writeFile(other / "scene.resolved.toml", text);
  expectRefused({"run", "--restart", other.string()}, "another scene");
  // A damaged checkpoint (one flipped byte): refused, not skipped.
  const fs::path damaged = work() / "damaged";
  fs::copy(dir, damaged, fs::copy_options::recursive);
  std::string bytes = readFile(damaged / "ckpt.bin");
  bytes[bytes.size() / 2] = static_cast<char>(bytes[bytes.size() / 2] ^ 0x10);
  writeFile(damaged / "ckpt.bin", bytes);
  expectRefused({"run", "--restart", damaged.string()}, "checksum");
  // A run that ended has nothing to continue.
  const ProcResult finished = run({"run", "--restart", dir.string(), "--quiet"});
  ASSERT_EQ(finished.exit_code, 0) << finished.describe();
  expectRefused({"run", "--restart", dir.string()}, "has ended");
}

// dt = 1.8 dt_crit (forced): Verlet is unstable (the measured threshold is 1.67,
// docs/accuracy.md). Caught by the energy check within the first checks, before any
// value overflows; the outputs and a diagnostic are written.
TEST(Instability, TimeStepAboveTheBoundStopsWithADiagnostic) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_instability_" + std::to_string(::getpid()));
  fs::remove_all(root);
  writeFile(root / "scene.toml", kScene);
  const ProcResult r = runPerigrain({"run", "scene.toml", "--quiet", "--out", "out", "--set", "solver.dt_factor=1.8",
                                     "--set", "solver.force_dt=true"},
                                    root, root / "capture");
  EXPECT_EQ(r.exit_code, 3) << r.describe();
  EXPECT_TRUE(contains(r.err, "numerical instability at step")) << r.err;
  EXPECT_TRUE(contains(r.err, "node")) << r.err;
  EXPECT_TRUE(contains(r.err, "time step")) << r.err;
  const json d = readJson(root / "out" / "diagnostic.json");
  ASSERT_TRUE(d.is_object()) << readFile(root / "out" / "diagnostic.json");
  EXPECT_LE(d.at("step").get<std::int64_t>(), 60) << "detected late: " << d.dump(2);
  EXPECT_GE(d.at("node").get<std::int64_t>(), 0);
  EXPECT_EQ(d.at("position").size(), 2u);
  EXPECT_DOUBLE_EQ(d.at("dt_over_dt_crit").get<double>(), 1.8);
  const json s = readJson(root / "out" / "summary.json");
  ASSERT_TRUE(s.is_object());
  EXPECT_FALSE(s.at("full_failure").get<bool>());
  EXPECT_TRUE(contains(s.at("stop_reason").get<std::string>(), "instability"));
  EXPECT_TRUE(fs::is_regular_file(root / "out" / "fields.h5"));
  EXPECT_FALSE(fs::exists(root / "out" / "fields.h5.partial"));
  std::error_code ec;
  fs::remove_all(root, ec);
}

// The non-finite check quotes the node in the scene's units. One displacement set
// beyond the check's bound (1e150 solver units) before the run, in a scene and in the
// same scene in SI units whose scales are powers of two (D = 2^-10 m, Em = 2^30 Pa,
// rho = 2^10 kg/m^3: bit-identical physics): the same node, and every number of the
// SI message is that of the nondimensional one times its scale (position and u in m,
// v in m/s, f in N/m = Pa m, dt in s), to the digits printed.
TEST(Instability, NonFiniteNodeIsQuotedInTheScenesUnits) {
  using namespace perigrain;
  const std::vector<std::string> small = {"sample.width=3", "sample.height=3", "sample.nodes_per_diameter=8",
                                          "sample.notch_length=0.5"};
  auto message = [](const std::vector<std::string>& sets) {
    const Scene user = defaultScene(sets);
    const Scene scene = toSolverUnits(user);
    const Sample sample = buildSample(scene);
    const DerivedConstants dc = deriveConstants(scene, sample);
    const BondPhysics physics(sample.materials, dc.dx, dc.horizon);
    GridStencilLayout layout(LayoutInputs{sample.sd, sample.horizon, sample.nodes, sample.notch});
    BondState state = makeInitialBondState(layout, sample.nodes, sample.notch);
    NodeFields nodes = sample.nodes;
    // Once loading has begun, every node moved by 2e150 along x: beyond the check's
    // bound, yet no bond's length changes (u_j - u_i rounds to 0 in x), so the loading
    // goes on and the first node's displacement and force are finite, the force not zero.
    struct Shift final : RunObserver {
      NodeFields* nodes = nullptr;
      void onHistory(const HistoryRow&) override {
        if (nodes)
          for (double& u : nodes->ux) u = 2e150;
        nodes = nullptr;
      }
    } observer;
    observer.nodes = &nodes;
    SerialComm comm(sample.sd.nx, sample.sd.ny, sample.sd.ghost, sample.sd.dx);
    SnapBackSolver solver(layout, physics, scene, sample, dc, nodes, state, observer, comm);
    solver.reportIn(unitScales(user));
    try {
      solver.run();
    } catch (const InstabilityError& e) {
      return std::string(e.what());
    }
    return std::string("no instability");
  };
  std::vector<std::string> si = small;
  for (const char* s : {"units.system=SI", "units.mean_diameter=0.0009765625", "materials.matrix.E=1073741824",
                        "materials.grain.E=1073741824", "materials.matrix.G=1.048576", "materials.matrix.density=1024",
                        "materials.grain.density=1024"})
    si.push_back(s);
  const std::string nd_text = message(small), si_text = message(si);
  const std::string number = "([-+0-9.einf]+)";
  const std::regex pattern("node (\\d+) at \\(" + number + ", " + number + "\\) (\\S+) has .* \\(u = \\(" + number +
                           ", " + number + "\\) (\\S+), v = \\(" + number + ", " + number + "\\) (\\S+), f = \\(" +
                           number + ", " + number + "\\) (\\S+)\\); likely cause: the time step \\(dt = " + number +
                           " (\\S+) = ");
  std::smatch nd, sm;
  ASSERT_TRUE(std::regex_search(nd_text, nd, pattern)) << nd_text;
  ASSERT_TRUE(std::regex_search(si_text, sm, pattern)) << si_text;
  EXPECT_EQ(nd[1], sm[1]) << "the same node";
  // The values of a quantity are groups [first, first + count), its unit the group after.
  struct Quantity {
    int first, count;
    double scale;
    const char *si_unit, *nd_unit;
    double digits;  // relative: what the message prints
  };
  for (const Quantity& q : {Quantity{2, 2, 0x1p-10, "m", "D", 1e-5}, Quantity{5, 2, 0x1p-10, "m", "D", 5e-3},
                            Quantity{8, 2, 0x1p10, "m/s", "D/(D*sqrt(rho_m/E_m))", 5e-3},
                            Quantity{11, 2, 0x1p20, "N/m", "E_m*D", 5e-3},
                            Quantity{14, 1, 0x1p-20, "s", "D*sqrt(rho_m/E_m)", 1e-5}}) {
    EXPECT_EQ(sm[q.first + q.count].str(), q.si_unit) << si_text;
    EXPECT_EQ(nd[q.first + q.count].str(), q.nd_unit) << nd_text;
    for (int g = q.first; g < q.first + q.count; ++g) {
      const double expected = std::stod(nd[g].str()) * q.scale, quoted = std::stod(sm[g].str());
      EXPECT_NEAR(quoted, expected, q.digits * std::abs(expected)) << g << "\n" << nd_text << "\n" << si_text;
    }
  }
  EXPECT_NE(std::stod(sm[12].str()), 0.0) << "a force of zero would scale to anything: " << si_text;
  EXPECT_EQ(si_text.find("E_m"), std::string::npos) << "no solver unit in an SI message: " << si_text;
}

// A stable run must not trip the energy check: the default damping and time step
// on the same sample run to full failure (the restart tests above do too, with
// checkpoints); here with the loading 10x faster, where the crack runs dynamically.
TEST(Instability, FastLoadingIsNotMistakenForABlowUp) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_fastload_" + std::to_string(::getpid()));
  fs::remove_all(root);
  writeFile(root / "scene.toml", kScene);
  const ProcResult r = runPerigrain({"run", "scene.toml", "--quiet", "--out", "out", "--set",
                                     "loading.strain_rate=2e-4", "--set", "solver.damping=0.1"},
                                    root, root / "capture");
  EXPECT_EQ(r.exit_code, 0) << r.describe();
  std::error_code ec;
  fs::remove_all(root, ec);
}

}  // namespace

namespace {

// The event solver polls SIGINT/SIGTERM once per event: exit 143, outputs complete.
TEST(SignalStop, EventSolverStopsCleanly) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_event_signal_" + std::to_string(::getpid()));
  fs::remove_all(root);
  writeFile(root / "scene.toml", kScene);
  const fs::path out = root / "out";
  // 64 x 64 nodes: thousands of events (seconds), stopped half a second after its start.
  const ProcResult r = runPerigrain({"run", "scene.toml", "--quiet", "--out", "out", "--set", "solver.method=event",
                                     "--set", "sample.width=8", "--set", "sample.height=8"},
                                    root, root / "capture", {}, 300, SignalPlan{SIGTERM, out / "fields.h5.partial", 0.5});
  EXPECT_EQ(r.exit_code, 128 + SIGTERM) << r.describe();
  const json s = readJson(out / "summary.json");
  ASSERT_TRUE(s.is_object()) << r.describe();
  EXPECT_EQ(s.at("stop_signal"), SIGTERM);
  EXPECT_TRUE(contains(readFile(out / "history.csv"), "stopped"));
  for (const auto& rel : listTree(out)) EXPECT_FALSE(rel.ends_with(".tmp") || rel.ends_with(".partial")) << rel;
  std::error_code ec;
  fs::remove_all(root, ec);
}

}  // namespace

namespace {

// Regression (verify --full, fracture.propagating_row_crack_sent_aW0.3 at 1.42 G):
// after the crack had crossed a homogeneous SENT plate, a one-node ligament kept the
// grips connected; the halves were dragged by the grips against the viscous damping
// (a constant ~1.5% of the peak), so no "stress below 1%" test passed, loading ran
// on to ~10x the peak strain and the bonds next to both grips broke across the width.
// Now the run ends once the stress stops growing with the strain: the dissipated
// energy per unit ligament is within 10% of the straight-cut G_line = 1.026 G.
// The SENT of `verify --full` (homogeneous 4 x 4 D plate, a/W = 0.3) at damping
// `damping` x critical: its last applied strain over the strain at the peak, and
// the energy released per unit ligament over G.
struct SentEnd {
  double final_strain_over_peak, released_per_ligament;
  json summary;
};
static SentEnd runSent(const std::string& tag, const std::string& damping) {
  const fs::path root = fs::temp_directory_path() / ("perigrain_ligament_" + tag + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  const ProcResult r = runPerigrain(
      {"run", "--quiet", "--out", "out", "--set", "sample.width=4", "--set", "sample.height=4", "--set",
       "sample.nodes_per_diameter=16", "--set", "sample.notch_length=1.2", "--set", "materials.psi=1", "--set",
       "materials.grain.E=1", "--set", "sample.grains.phi=0.05", "--set", "output.snapshots=0", "--set",
       "loading.strain_rate=5e-6", "--set", "solver.kappa_fraction=0.01", "--set", "solver.damping=" + damping},
      root, root / "capture");
  EXPECT_EQ(r.exit_code, 0) << r.describe();
  SentEnd e{};
  e.summary = readJson(root / "out" / "summary.json");
  if (!e.summary.is_object()) return e;
  const double gm = 1e-6, ligament = 4.0 - 1.2;
  e.released_per_ligament = e.summary.at("released_energy").get<double>() / ligament / gm;
  const std::string h = readFile(root / "out" / "history.csv");
  const auto last = h.rfind('\n', h.size() - 2);
  const std::string row = h.substr(last + 1);
  const auto c1 = row.find(','), c2 = row.find(',', c1 + 1), c3 = row.find(',', c2 + 1);
  e.final_strain_over_peak = std::stod(row.substr(c2 + 1, c3 - c2 - 1)) / e.summary.at("strain_at_peak").get<double>();
  std::error_code ec;
  fs::remove_all(root, ec);
  return e;
}

TEST(SnapBackRegression, ResidualLigamentDoesNotKeepTheGripsLoading) {
  const SentEnd e = runSent("d1_", "1");
  ASSERT_TRUE(e.summary.is_object());
  EXPECT_LT(e.released_per_ligament, 1.15) << "dissipated " << e.released_per_ligament << " G per unit ligament: "
                                           << e.summary.dump(2);
  EXPECT_GT(e.released_per_ligament, 1.0);
  EXPECT_LT(std::abs(e.summary.at("final_stress_over_sigma_m").get<double>()),
            0.01 * e.summary.at("peak_stress_over_sigma_m").get<double>());
  // The last applied strain: close to the peak's, not ~10x it.
  EXPECT_LT(e.final_strain_over_peak, 2.0);
}

// Broke in the 700 x 700 paper-size sample: the drag of the two halves dragged
// through a hinge by the grips (gamma·m·v, growing with damping x rate x H^2) was
// 5.6% of the peak there, above the 5% ceiling of the no-stiffness window, which
// therefore never opened; loading ran on. At 3x critical damping this small SENT
// shows the same (before the fix: 5.3x the peak strain, 41,320 steps); the window
// now tests the reaction less the drag.
TEST(SnapBackRegression, DragOfDraggedHalvesDoesNotHideTheLostStiffness) {
  const SentEnd e = runSent("d3_", "3");
  ASSERT_TRUE(e.summary.is_object());
  EXPECT_LT(e.final_strain_over_peak, 2.0) << e.summary.dump(2);
  EXPECT_LT(e.released_per_ligament, 1.15) << e.summary.dump(2);
  EXPECT_TRUE(e.summary.at("full_failure").get<bool>());
}

}  // namespace
