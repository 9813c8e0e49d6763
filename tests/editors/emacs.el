;;; emacs.el --- CI's Emacs test: eglot drives `silo lsp'  -*- lexical-binding: t -*-

;; With editors/emacs/silo.el as the user's configuration, eglot (Emacs 28 with Debian's
;; elpa-eglot, or Emacs 29+) opens a file with a misspelt unit and waits for the checker's
;; diagnostic through flymake, hovers a key, completes inside a block, applies the quick fix and
;; waits for the diagnostic to go, and formats the buffer.  Any wrong result, or a server that
;; does not answer in 30 s, exits Emacs with status 1.  Run by scripts/emacs-test.sh:
;;   SILO_BIN=target/release/silo emacs --batch -l tests/editors/emacs.el

(require 'eglot)
(require 'flymake)
(setq silo-program (getenv "SILO_BIN"))
(load (expand-file-name "editors/emacs/silo.el"))

(defun silo-test-fail (fmt &rest args)
  (princ (format "emacs test FAILED: %s\n" (apply #'format fmt args)) #'external-debugging-output)
  (kill-emacs 1))

(defmacro silo-test-check (cond fmt &rest args)
  `(unless ,cond (silo-test-fail ,fmt ,@args)))

(defun silo-test-wait (pred secs)
  "Run the event loop until PRED holds or SECS pass; PRED's value."
  (let ((end (+ (float-time) secs)))
    (while (and (not (funcall pred)) (< (float-time) end))
      (accept-process-output nil 0.05))
    (funcall pred)))

(defun silo-test-line (n)
  (save-excursion
    (goto-char (point-min))
    (forward-line (1- n))
    (buffer-substring-no-properties (line-beginning-position) (line-end-position))))

(defun silo-test-request (method params)
  (jsonrpc-request (eglot--current-server-or-lose) method params :timeout 30))

(condition-case err
    (let* ((dir (make-temp-file "silo-emacs" t))
           (file (expand-file-name "demo.silo" dir)))
      (with-temp-file file
        (insert "import \"std/paper2018.silo\"\nexperiment demo {\n  silo { width = 20 cms }\n  grains{count=300}\n}\n"))
      (find-file file)
      (silo-test-check (eq major-mode 'silo-mode) "major mode %s, not silo-mode" major-mode)
      ;; `eglot-ensure' (silo-mode-hook) starts the server after the command that opened the
      ;; file; a batch run has no command loop, so run what it deferred.
      (run-hooks 'post-command-hook)
      (unless (eglot-current-server) (apply #'eglot (eglot--guess-contact)))
      (silo-test-check (silo-test-wait #'eglot-current-server 30) "eglot started no server")

      ;; The misspelt unit's diagnostic, through flymake, on line 3.
      (silo-test-check (silo-test-wait #'flymake-diagnostics 30) "no diagnostic within 30 s")
      (let* ((d (car (flymake-diagnostics)))
             (text (flymake-diagnostic-text d)))
        (silo-test-check (string-match-p "cms" text) "diagnostic: %s" text)
        (silo-test-check (= (line-number-at-pos (flymake-diagnostic-beg d)) 3)
                         "diagnostic on line %d" (line-number-at-pos (flymake-diagnostic-beg d)))
        (princ (format "diagnostic: %s\n" (car (split-string text "\n")))))

      ;; Hover on `width'.
      (goto-char (point-min)) (forward-line 2) (move-to-column 11)
      (let* ((h (silo-test-request :textDocument/hover (eglot--TextDocumentPositionParams)))
             (v (plist-get (plist-get h :contents) :value)))
        (silo-test-check (and v (string-match-p "silo\\.width" v)) "hover: %S" h)
        (princ (format "hover: %s\n" (car (split-string v "\n")))))

      ;; Completion inside `grains{ }'.
      (goto-char (point-min)) (forward-line 3) (move-to-column 9)
      (let* ((c (silo-test-request :textDocument/completion (eglot--CompletionParams)))
             (items (if (vectorp c) c (plist-get c :items)))
             (labels (mapcar (lambda (i) (plist-get i :label)) items)))
        (silo-test-check (and (member "radius" labels) (member "friction" labels))
                         "completion: %S" labels)
        (princ (format "completion: %d items, radius and friction among them\n" (length labels))))

      ;; The quick fix, applied: `cms' becomes `cm', and the diagnostic goes.
      (let* ((d (car (flymake-diagnostics)))
             (actions (eglot-code-actions (flymake-diagnostic-beg d) (flymake-diagnostic-end d)))
             (a (car actions)))
        (silo-test-check (and a (plist-get a :edit)) "code actions: %S" actions)
        (eglot--apply-workspace-edit (plist-get a :edit))
        ;; eglot sends the change and flymake asks again on idle timers, which a batch run
        ;; never reaches: do both now.
        (eglot--signal-textDocument/didChange)
        (flymake-start)
        (silo-test-check (equal (silo-test-line 3) "  silo { width = 20 cm }")
                         "after the fix: %S" (silo-test-line 3))
        (silo-test-check (silo-test-wait (lambda () (null (flymake-diagnostics))) 30)
                         "the diagnostic stayed after the fix: %S"
                         (mapcar #'flymake-diagnostic-text (flymake-diagnostics)))
        (princ (format "code action: %s; no diagnostics left\n" (plist-get a :title))))

      ;; Formatting (silo fmt's layout).
      (eglot-format-buffer)
      (silo-test-check (equal (silo-test-line 4) "  grains { count = 300 }")
                       "after formatting: %S" (silo-test-line 4))
      (princ (format "formatting: %S\n" (silo-test-line 4)))
      (set-buffer-modified-p nil)
      (ignore-errors (eglot-shutdown (eglot-current-server)))
      (delete-directory dir t)
      (princ "emacs test passed\n")
      (kill-emacs 0))
  (error (silo-test-fail "%S" err)))
;;; emacs.el ends here
