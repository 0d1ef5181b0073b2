//! The `fetch_sim` node: see `pqm_nodes::fetch_sim` (`fetch_sim --help` lists its parameters and topics).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    pqm_nodes::runtime::node::main(&pqm_nodes::fetch_sim::spec(), pqm_nodes::fetch_sim::run)
}
