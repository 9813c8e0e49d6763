;;; silo.el --- silo experiment files, with the silo language server through eglot  -*- lexical-binding: t -*-

;; A major mode for .silo files (`//' and `#' comments, keywords highlighted) that starts
;; `silo lsp' through eglot: the checker's diagnostics (flymake), hover, completion, go to
;; definition, references, quick fixes, formatting.  eglot is built into Emacs 29+; on Emacs 28
;; install it (Debian 12: `apt install elpa-eglot').  Load this file from your init file:
;;   (load "/path/to/silo/editors/emacs/silo.el")
;; `silo' must be on PATH, or set `silo-program' before loading.  This is the configuration
;; CI's Emacs test (tests/editors/emacs.el) runs, unchanged.

(defvar silo-program "silo"
  "The silo executable; eglot runs `silo-program lsp'.")

(defvar silo-mode-syntax-table
  (let ((st (make-syntax-table)))
    (modify-syntax-entry ?/ ". 12" st)
    (modify-syntax-entry ?# "<" st)
    (modify-syntax-entry ?\n ">" st)
    (modify-syntax-entry ?_ "_" st)
    (modify-syntax-entry ?. "_" st)
    st)
  "Syntax table of `silo-mode'.")

(defvar silo-font-lock-keywords
  `((,(regexp-opt '("import" "experiment" "let" "stage" "until" "check" "probe" "on" "every"
                    "steps" "step" "sweep" "hook" "in" "rhai" "or" "and")
                  'symbols)
     . font-lock-keyword-face)
    (,(regexp-opt '("silo" "grains" "contact" "integrator" "neighbor") 'symbols)
     . font-lock-type-face))
  "Highlighting of `silo-mode' (the server knows the rest).")

;;;###autoload
(define-derived-mode silo-mode prog-mode "silo"
  "Major mode for silo experiment files."
  (setq-local comment-start "// ")
  (setq-local comment-start-skip "\\(//+\\|#+\\)\\s-*")
  (setq-local indent-tabs-mode nil)
  (setq-local font-lock-defaults '(silo-font-lock-keywords)))

;;;###autoload
(add-to-list 'auto-mode-alist '("\\.silo\\'" . silo-mode))

(with-eval-after-load 'eglot
  (add-to-list 'eglot-server-programs `(silo-mode ,silo-program "lsp")))

(add-hook 'silo-mode-hook #'eglot-ensure)

(provide 'silo)
;;; silo.el ends here
