// gyrofuse man-page and gyrofuse bash-completion: the manual page and the bash completion,
// generated from the CLI11 definition itself, so that neither can drift from the commands. Both
// are hidden; the build runs them (app/CMakeLists.txt) and `cmake --install` installs the output.
#include <fmt/format.h>

#include <fstream>
#include <sstream>

#include "app.hpp"
#include "gyrofuse/base/atomic_file.hpp"

namespace gyrofuse::app {

namespace {

/// Text made safe for roff: backslashes escaped, a leading dot or quote neutralised, hyphens
/// written as minus signs where they are option syntax.
std::string roff(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (c == '\\') out += "\\e";
    else if (c == '-') out += "\\-";
    else out += c;
  }
  if (!out.empty() && (out[0] == '.' || out[0] == '\'')) out = "\\&" + out;
  return out;
}

/// The visible subcommands: those with a help group (hidden ones have none).
std::vector<const CLI::App*> commands(const CLI::App& app) {
  std::vector<const CLI::App*> out;
  for (const CLI::App* c : app.get_subcommands([](const CLI::App* s) { return !s->get_group().empty(); })) out.push_back(c);
  return out;
}

/// The visible options of a command (not the hidden group, not --help), positionals last.
std::vector<const CLI::Option*> options(const CLI::App& command) {
  std::vector<const CLI::Option*> named, positional;
  for (const CLI::Option* o : command.get_options()) {
    if (o->get_group().empty() || o->get_name() == "--help") continue;
    (o->get_positional() && o->get_lnames().empty() && o->get_snames().empty() ? positional : named).push_back(o);
  }
  named.insert(named.end(), positional.begin(), positional.end());
  return named;
}

/// An option's spellings and its value, as the synopsis shows them: "-o, --out TEXT".
std::string spelled(const CLI::Option& o) {
  std::string names;
  for (const std::string& s : o.get_snames()) names += (names.empty() ? "-" : ", -") + s;
  for (const std::string& l : o.get_lnames()) names += (names.empty() ? "--" : ", --") + l;
  if (names.empty()) return o.get_name();
  return o.get_type_size() != 0 ? names + " " + o.get_type_name() : names;
}

std::string man_page(const CLI::App& app) {
  std::ostringstream m;
  m << ".TH GYROFUSE 1 \"\" \"gyrofuse " << kVersion << "\" \"User Commands\"\n"
    << ".SH NAME\ngyrofuse \\- " << roff(app.get_description().substr(app.get_description().find(':') + 2)) << "\n"
    << ".SH SYNOPSIS\n.B gyrofuse\n\\fICOMMAND\\fR [\\fIOPTIONS\\fR]\n"
    << ".SH DESCRIPTION\nEach command below is one job; \\fBgyrofuse \\fICOMMAND\\fB \\-\\-help\\fR prints the same text.\n"
    << "The documents in /usr/share/doc/gyrofuse (docs/ in the source) describe the methods.\n.SH COMMANDS\n";
  for (const CLI::App* c : commands(app)) {
    m << ".SS \"" << roff(c->get_name()) << "\"\n" << roff(c->get_description()) << "\n";
    for (const CLI::Option* o : options(*c)) m << ".TP\n.B " << roff(spelled(*o)) << "\n" << roff(o->get_description()) << "\n";
  }
  m << ".SH \"EXIT STATUS\"\n" << roff(app.get_footer().substr(app.get_footer().find(':') + 2)) << "\n";
  return m.str();
}

std::string bash_completion(const CLI::App& app) {
  std::ostringstream b;
  std::string names;
  for (const CLI::App* c : commands(app)) names += (names.empty() ? "" : " ") + c->get_name();
  b << "# bash completion of gyrofuse, generated from its command definitions (gyrofuse bash-completion).\n"
    << "_gyrofuse() {\n  local cur=${COMP_WORDS[COMP_CWORD]} opts\n"
    << "  if [ \"$COMP_CWORD\" -eq 1 ]; then\n    COMPREPLY=($(compgen -W \"" << names << " --help --version\" -- \"$cur\"))\n    return\n  fi\n"
    << "  case \"${COMP_WORDS[1]}\" in\n";
  for (const CLI::App* c : commands(app)) {
    std::string opts;
    for (const CLI::Option* o : options(*c)) {
      for (const std::string& s : o->get_snames()) opts += " -" + s;
      for (const std::string& l : o->get_lnames()) opts += " --" + l;
    }
    b << "    " << c->get_name() << ") opts=\"--help" << opts << "\" ;;\n";
  }
  b << "    *) opts=\"\" ;;\n  esac\n"
    << "  if [[ $cur == -* ]]; then COMPREPLY=($(compgen -W \"$opts\" -- \"$cur\")); else COMPREPLY=($(compgen -f -- \"$cur\")); fi\n"
    << "}\ncomplete -o filenames -F _gyrofuse gyrofuse\n";
  return b.str();
}

void add_generator(CLI::App& app, Runner& run, const char* name, const char* what, std::string (*make)(const CLI::App&)) {
  auto out = std::make_shared<std::string>();
  CLI::App* c = app.add_subcommand(name, what)->group("");
  c->add_option("--out", *out, "File to write (default: standard output)");
  c->callback([&app, &run, out, make] {
    run = [&app, out, make] {
      const std::string text = make(app);
      if (out->empty()) fmt::print("{}", text);
      else write_file_atomically(*out, text);
      return kOk;
    };
  });
}

}  // namespace

void add_docs_commands(CLI::App& app, Runner& run) {
  add_generator(app, run, "man-page", "Write the manual page gyrofuse.1 (roff), a section per command", man_page);
  add_generator(app, run, "bash-completion", "Write the bash completion of every command and option", bash_completion);
}

}  // namespace gyrofuse::app
