//! The `pqm_node` node: see `pqm_nodes::pqm_node` (`pqm_node --help` lists its parameters and topics).

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    pqm_nodes::runtime::node::main(&pqm_nodes::pqm_node::spec(), pqm_nodes::pqm_node::run)
}
