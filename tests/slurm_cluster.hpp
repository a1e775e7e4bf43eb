#pragma once
// A real single-node Slurm for tests: munged, slurmctld and slurmd (Debian's packages, installed
// by cmake/deps.sh) started in the foreground in a temporary folder, with their own key, socket,
// state, configuration and ports on 127.0.0.1. SLURM_CONF points the clients (sbatch, squeue,
// gyrofuse's children) at it while it lives. Every daemon is stopped by its pid in the
// destructor, so a failing test stops them too; PR_SET_PDEATHSIG stops them if the test
// process itself dies.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <pwd.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "process.hpp"

namespace gyrofuse::test {

class SlurmCluster {
 public:
  /// Starts the daemons and waits until the node is idle; `error()` says why when it is not.
  SlurmCluster() {
    dir_ = std::filesystem::temp_directory_path() / ("gyrofuse_slurm_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    for (const char* d : {"munge", "state", "spool"}) std::filesystem::create_directories(dir_ / d);
    // munged refuses a socket whose parent folders others cannot search.
    std::filesystem::permissions(dir_, std::filesystem::perms(0755));
    std::filesystem::permissions(dir_ / "munge", std::filesystem::perms(0755));
    write_munge_key();
    start({"munged", "-F", "--force", "-S", socket().string(), "--key-file=" + (dir_ / "munge" / "munge.key").string(),
           "--log-file=" + (dir_ / "munge" / "munged.log").string(), "--pid-file=" + (dir_ / "munge" / "munged.pid").string(),
           "--seed-file=" + (dir_ / "munge" / "munged.seed").string()},
          "munged.out");
    if (!wait_for([&] { return std::filesystem::exists(socket()); }, 10.0)) {
      error_ = "munged made no socket";
      return;
    }
    write_config();
    ::setenv("SLURM_CONF", conf().c_str(), 1);
    start({"slurmctld", "-D", "-f", conf().string()}, "slurmctld.out");
    start({"slurmd", "-D", "-N", kNode, "-f", conf().string()}, "slurmd.out");
    if (!wait_for([] { return shell("sinfo -h -N -o %t").out.rfind("idle", 0) == 0; }, 30.0)) {
      error_ = "the node did not become idle: " + shell("sinfo -N; tail -n 5 " + (dir_ / "slurmctld.log").string()).out;
      return;
    }
    ready_ = true;
  }
  ~SlurmCluster() {
    if (ready_) shell("scancel --user=" + user());
    for (auto it = pids_.rbegin(); it != pids_.rend(); ++it) stop(*it);
    ::unsetenv("SLURM_CONF");
    std::filesystem::remove_all(dir_);
  }
  SlurmCluster(const SlurmCluster&) = delete;
  SlurmCluster& operator=(const SlurmCluster&) = delete;

  [[nodiscard]] bool ready() const { return ready_; }
  [[nodiscard]] const std::string& error() const { return error_; }
  [[nodiscard]] std::filesystem::path conf() const { return dir_ / "slurm.conf"; }

  /// Polls `done` every 0.1 s for up to `timeout_s`.
  template <class F>
  static bool wait_for(F done, double timeout_s) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      if (done()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return done();
  }

 private:
  static constexpr const char* kNode = "gfnode";

  std::filesystem::path socket() const { return dir_ / "munge" / "munge.socket"; }
  static std::string user() { return ::getpwuid(::geteuid())->pw_name; }

  void write_munge_key() {
    std::random_device rd;
    std::ofstream key(dir_ / "munge" / "munge.key", std::ios::binary);
    for (int i = 0; i < 1024; ++i) key.put(static_cast<char>(rd() & 0xff));
    key.close();
    std::filesystem::permissions(dir_ / "munge" / "munge.key", std::filesystem::perms::owner_read | std::filesystem::perms::owner_write);
  }

  /// A TCP port on 127.0.0.1 free now (bound to port 0, read back, closed).
  static int free_port() {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof a;
    ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
    ::close(fd);
    return ntohs(a.sin_port);
  }

  /// The settings measured to work as root in a container: no cgroups, no accounting; the
  /// dependency that can never be met kills its job; no batch scheduling delay.
  void write_config() {
    const std::string d = dir_.string();
    std::ofstream c(conf());
    c << "ClusterName=gyrofuse-test\nSlurmctldHost=localhost(127.0.0.1)\n"
      << "SlurmctldPort=" << free_port() << "\nSlurmdPort=" << free_port() << "\n"
      << "AuthType=auth/munge\nCredType=cred/munge\nAuthInfo=socket=" << socket().string() << "\n"
      << "SlurmUser=" << user() << "\nSlurmdUser=" << user() << "\n"
      << "StateSaveLocation=" << d << "/state\nSlurmdSpoolDir=" << d << "/spool\n"
      << "SlurmctldPidFile=" << d << "/slurmctld.pid\nSlurmdPidFile=" << d << "/slurmd.pid\n"
      << "SlurmctldLogFile=" << d << "/slurmctld.log\nSlurmdLogFile=" << d << "/slurmd.log\n"
      << "ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nJobAcctGatherType=jobacct_gather/none\n"
      << "AccountingStorageType=accounting_storage/none\nMpiDefault=none\nReturnToService=2\n"
      << "SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\nSlurmdParameters=config_overrides\n"
      << "DependencyParameters=kill_invalid_depend\nSchedulerParameters=batch_sched_delay=0\n"
      << "NodeName=" << kNode << " NodeHostname=localhost NodeAddr=127.0.0.1 CPUs=" << std::thread::hardware_concurrency()
      << " State=UNKNOWN\nPartitionName=gyrofuse Nodes=" << kNode << " Default=YES MaxTime=INFINITE State=UP\n";
  }

  void start(std::vector<std::string> args, const std::string& log) {
    const std::string out = (dir_ / log).string();
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGTERM);
      std::freopen(out.c_str(), "w", stdout);
      ::dup2(::fileno(stdout), 2);
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execvp(argv[0], argv.data());
      ::_exit(127);
    }
    if (pid > 0) pids_.push_back(pid);
  }

  /// SIGTERM, then SIGKILL after 5 s; reaped either way.
  static void stop(pid_t pid) {
    ::kill(pid, SIGTERM);
    const bool ended = wait_for([pid] { return ::waitpid(pid, nullptr, WNOHANG) == pid; }, 5.0);
    if (!ended) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, nullptr, 0);
    }
  }

  std::filesystem::path dir_;
  std::vector<pid_t> pids_;
  bool ready_ = false;
  std::string error_;
};

}  // namespace gyrofuse::test
