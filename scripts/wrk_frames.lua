-- wrk script: each wrk thread drives its own rowguard session over REST, posting one
-- frame per request with a strictly increasing timestamp.
-- Usage: wrk -t16 -c16 -d10s -s scripts/wrk_frames.lua http://127.0.0.1:8080 -- ID1 ID2 ...
local threads = {}
local counter = 0

function setup(thread)
  counter = counter + 1
  thread:set("index", counter)
  table.insert(threads, thread)
end

function init(args)
  session = args[index]
  t = 0
end

function request()
  t = t + 1
  local y = -30 + (t % 20)
  local body = string.format(
    '{"timestamp_s":%d,"ego":{"x":1.75,"y":%d,"speed":4.0},"objects":{"objects":[' ..
    '{"id":7,"class":"vehicle","x":20.0,"y":1.75,"vx":-4.0}]}}', t, y)
  return wrk.format("POST", "/v1/sessions/" .. session .. "/frames",
    {["content-type"] = "application/json"}, body)
end

function response(status, headers, body)
  if status ~= 200 then
    io.stderr:write("status " .. status .. ": " .. body .. "\n")
  end
end
