"""The development tools over MCP, for any MCP-capable coding agent: the same per-cell tools as the
built-in loop, authenticated by an agent key (ENCORE_KEY over stdio; the bearer token over HTTP).

    encore mcp                                   # stdio; the key from ENCORE_KEY or --key
    encore mcp --transport streamable-http --port 8765   # clients send Authorization: Bearer <agent key>
"""

from __future__ import annotations

import anyio.to_thread
import mcp_types
from mcp.server.auth.middleware.auth_context import get_access_token
from mcp.server.auth.provider import AccessToken
from mcp.server.auth.settings import AuthSettings
from mcp.server.mcpserver import MCPServer

from server.agents.loop import SYSTEM
from server.agents.tools import CellTools, ToolError
from server.client import ApiClient, ApiFailure

INSTRUCTIONS = SYSTEM + "\nEvery tool acts on your one cell; call read_brief first."


class AgentKeyVerifier:
    """A bearer token is valid when it is an Encore agent key the server accepts."""

    def __init__(self, url: str):
        self.url = url.rstrip("/")

    async def verify_token(self, token: str) -> AccessToken | None:
        me = await anyio.to_thread.run_sync(whoami, self.url, token)
        if me is None or me["role"] != "agent":
            return None
        return AccessToken(token=token, client_id=f"encore-key-{me['key_id']}", scopes=["agent"])


def whoami(url: str, token: str) -> dict | None:
    """What the server says of this key (GET /me), or None if it does not accept it."""
    try:
        with ApiClient(url, token, timeout=10) as api:
            return api.get("/me")
    except ApiFailure:
        return None


def _content(blocks: list[dict]) -> list:
    return [mcp_types.ImageContent(type="image", data=b["data"], mime_type=b["media_type"]) if b["type"] == "image"
            else mcp_types.TextContent(type="text", text=b["text"]) for b in blocks]


def build(url: str, key: str | None = None, cell: str | None = None, http: bool = False,
          public_url: str = "http://127.0.0.1:8765") -> MCPServer:
    """An MCP server whose tools use `key` (stdio) or each request's bearer token (HTTP)."""
    options = {}
    if http:
        options = {"token_verifier": AgentKeyVerifier(url),
                   "auth": AuthSettings(issuer_url=url, resource_server_url=public_url, required_scopes=["agent"])}
    server = MCPServer("encore", instructions=INSTRUCTIONS, **options)

    def tools() -> CellTools:
        token = key
        if token is None:
            access = get_access_token()
            token = access.token if access else None
        if token is None:
            raise ToolError("no agent key: set ENCORE_KEY, or send it as the bearer token")
        me = whoami(url, token)
        if me is None:
            raise ToolError("the agent key was not accepted")
        cells = me["cells"]
        chosen = cell or (cells[0] if len(cells) == 1 else None)
        if chosen is None or chosen not in cells:
            raise ToolError(f"name the cell (encore mcp --cell); this key has {', '.join(cells)}")
        return CellTools(url, token, chosen)

    async def call(name: str, **arguments) -> list:
        def work():
            cell_tools = None
            try:
                cell_tools = tools()
                return _content(cell_tools.call(name, arguments))
            except ToolError as exc:
                return [mcp_types.TextContent(type="text", text=f"error: {exc}")]
            finally:
                if cell_tools is not None:
                    cell_tools.close()

        return await anyio.to_thread.run_sync(work)

    @server.tool(description="The cell's brief: task, robot, API reference, budgets, packs, rules.")
    async def read_brief() -> list:
        return await call("read_brief")

    @server.tool(description="Every file of every pack of this cell, with its size.")
    async def list_pack_files() -> list:
        return await call("list_pack_files")

    @server.tool(description="One pack file: JSON as text (long arrays summarized), .npy summarized, PNG as image.")
    async def read_pack_file(pack: int, path: str) -> list:
        return await call("read_pack_file", pack=pack, path=path)

    @server.tool(description="Run Python on the packs (working directory: pack_0/, pack_1/ ..., read-only); "
                             "printed output, show(array) images and matplotlib figures come back.")
    async def run_analysis(code: str) -> list:
        return await call("run_analysis", code=code)

    @server.tool(description="Submit a version of the policy program; returns its name (CELL@NUMBER) and the "
                             "static check.")
    async def submit_program(source: str) -> list:
        return await call("submit_program", source=source)

    @server.tool(description="Run a version (CELL@NUMBER) on development seeds (e.g. '51-53') and wait; returns "
                             "what happened, each capture with its frame hash.")
    async def run_development(version: str | int, seeds: str) -> list:
        return await call("run_development", version=version, seeds=seeds)

    @server.tool(description="A frame your program captured in a development episode (by the hash the trace lists).")
    async def read_frame(run: int, seed: int, frame: str) -> list:
        return await call("read_frame", run=run, seed=seed, frame=frame)

    @server.tool(description="Freeze a version (CELL@NUMBER): the one the sealed evaluation will run. Final.")
    async def freeze(version: str | int) -> list:
        return await call("freeze", version=version)

    return server
