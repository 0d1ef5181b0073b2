//! The `fetch_sim` node: see `pqm_nodes::sim_node` (`fetch_sim --help` lists its parameters and topics).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    pqm_nodes::node::main(&pqm_nodes::sim_node::spec(), pqm_nodes::sim_node::run)
}
