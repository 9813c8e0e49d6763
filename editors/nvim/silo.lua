-- silo in Neovim's built-in LSP client (Neovim 0.7 and later): the filetype, `silo lsp` started
-- for every .silo buffer, `//` comments. Copy this file to ~/.config/nvim/plugin/silo.lua (or
-- `dofile()` it from init.lua). `silo` must be on PATH, or set
--   vim.g.silo_cmd = { "/path/to/silo", "lsp" }
-- before this file runs. This is the configuration CI's Neovim test (tests/editors/nvim.lua)
-- runs with, unchanged.
vim.cmd([[autocmd BufRead,BufNewFile *.silo setfiletype silo]])

vim.api.nvim_create_autocmd("FileType", {
  pattern = "silo",
  callback = function(args)
    vim.bo[args.buf].commentstring = "// %s"
    local config = {
      name = "silo",
      cmd = vim.g.silo_cmd or { "silo", "lsp" },
      root_dir = vim.fn.fnamemodify(vim.api.nvim_buf_get_name(args.buf), ":p:h"),
    }
    if vim.lsp.start then
      -- Neovim 0.8+: starts the server once and attaches every .silo buffer to it.
      vim.lsp.start(config, { bufnr = args.buf })
    else
      -- Neovim 0.7 (Debian 12's): the same by hand.
      if not vim.g.silo_client_id then
        vim.g.silo_client_id = vim.lsp.start_client(config)
      end
      vim.lsp.buf_attach_client(args.buf, vim.g.silo_client_id)
    end
  end,
})
