-- CI's editor test: Neovim's own LSP client, headless, with editors/nvim/silo.lua as the user's
-- configuration, drives `silo lsp` the way a user does: open a file with a misspelt unit, wait
-- for the diagnostic, hover a key, complete in a block, apply the quick fix, format. Each result
-- is checked; any failure (or a server that never answers) exits Neovim with status 1.
-- Run by scripts/nvim-test.sh:
--   SILO_BIN=target/release/silo nvim --headless -u NONE -i NONE -n \
--     -c "luafile editors/nvim/silo.lua" -c "luafile tests/editors/nvim.lua"
local function fail(msg)
  io.stderr:write("\nnvim test FAILED: " .. msg .. "\n")
  vim.cmd("cquit 1")
end

local function check(cond, msg)
  if not cond then
    error(msg, 0)
  end
end

local function request(method, params)
  local res = vim.lsp.buf_request_sync(0, method, params, 20000)
  check(res, method .. ": no answer in 20 s")
  for _, r in pairs(res) do
    check(not r.err, method .. ": " .. vim.inspect(r.err))
    return r.result
  end
  error(method .. ": no client answered", 0)
end

local function run()
  local dir = vim.fn.tempname()
  vim.fn.mkdir(dir, "p")
  local path = dir .. "/demo.silo"
  vim.fn.writefile({
    'import "std/paper2018.silo"',
    "experiment demo {",
    "  silo { width = 20 cms }",
    "  grains{count=300}",
    "}",
  }, path)
  vim.cmd("edit " .. path)
  check(vim.bo.filetype == "silo", "filetype is '" .. vim.bo.filetype .. "', not silo")

  -- The diagnostic of the misspelt unit: the checker's code, at `cms` (line 3, column 21).
  check(vim.wait(30000, function() return #vim.diagnostic.get(0) > 0 end, 50),
    "no diagnostic within 30 s")
  local d = vim.diagnostic.get(0)
  check(#d == 1, "expected one diagnostic, got " .. vim.inspect(d))
  d = d[1]
  local code = d.code or (d.user_data and d.user_data.lsp and d.user_data.lsp.code)
  check(d.lnum == 2 and d.col == 20, "diagnostic at " .. d.lnum .. ":" .. d.col)
  check(d.message:find("cms", 1, true), "message: " .. d.message)
  check(type(code) == "string" and code:sub(1, 1) == "E", "code: " .. vim.inspect(code))
  print("diagnostic: " .. code .. " " .. d.message:gsub("\n.*", ""))

  -- Hover on `width`.
  vim.api.nvim_win_set_cursor(0, { 3, 11 })
  local h = request("textDocument/hover", vim.lsp.util.make_position_params())
  local hv = type(h.contents) == "table" and (h.contents.value or "") or tostring(h.contents)
  check(hv:find("silo.width", 1, true) and hv:find("length", 1, true), "hover: " .. hv)
  print("hover: " .. hv:gsub("\n.*", ""))

  -- Completion inside `grains{ }`.
  vim.api.nvim_win_set_cursor(0, { 4, 9 })
  local c = request("textDocument/completion", vim.lsp.util.make_position_params())
  local items = c.items or c
  local labels = {}
  for _, i in ipairs(items) do labels[i.label] = true end
  check(labels.radius and labels.friction, "completion: " .. vim.inspect(vim.tbl_keys(labels)))
  print("completion: " .. #items .. " items, radius and friction among them")

  -- The quick fix for the diagnostic, applied: `cms` becomes `cm`, and the diagnostic goes.
  local range = {
    start = { line = d.lnum, character = d.col },
    ["end"] = { line = d.end_lnum, character = d.end_col },
  }
  local lsp_d = { range = range, message = d.message, code = code, severity = d.severity, source = d.source }
  local actions = request("textDocument/codeAction", {
    textDocument = vim.lsp.util.make_text_document_params(),
    range = range,
    context = { diagnostics = { lsp_d } },
  })
  check(actions and actions[1] and actions[1].edit, "code actions: " .. vim.inspect(actions))
  vim.lsp.util.apply_workspace_edit(actions[1].edit, "utf-16")
  local line3 = vim.api.nvim_buf_get_lines(0, 2, 3, false)[1]
  check(line3 == "  silo { width = 20 cm }", "after the fix: '" .. line3 .. "'")
  check(vim.wait(30000, function() return #vim.diagnostic.get(0) == 0 end, 50),
    "the diagnostic stayed after the fix: " .. vim.inspect(vim.diagnostic.get(0)))
  print("code action: " .. actions[1].title .. "; no diagnostics left")

  -- With the file free of errors the hover also says what `width` lowers to (CGS).
  vim.api.nvim_win_set_cursor(0, { 3, 11 })
  local h2 = request("textDocument/hover", vim.lsp.util.make_position_params())
  local hv2 = type(h2.contents) == "table" and (h2.contents.value or "") or tostring(h2.contents)
  check(hv2:find("lowers to `20 cm`", 1, true), "hover after the fix: " .. hv2)
  print("hover: lowers to `20 cm`")

  -- Formatting (silo fmt's layout) applied to the buffer.
  local edits = request("textDocument/formatting", {
    textDocument = vim.lsp.util.make_text_document_params(),
    options = { tabSize = 2, insertSpaces = true },
  })
  vim.lsp.util.apply_text_edits(edits, 0, "utf-16")
  local line4 = vim.api.nvim_buf_get_lines(0, 3, 4, false)[1]
  check(line4 == "  grains { count = 300 }", "after formatting: '" .. line4 .. "'")
  print("formatting: '" .. line4 .. "'")

  vim.fn.delete(dir, "rf")
end

local ok, err = pcall(run)
if not ok then
  fail(tostring(err))
else
  print("nvim test passed")
  vim.cmd("qall!")
end
